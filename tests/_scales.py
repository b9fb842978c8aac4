"""Physical scales for comparing two runs to round-off (docs/verification.md, "What identical
means in the tests").

A tolerance is `rtol x scale`, with the scale taken from the case (the final strain, the
specimen's elastic stress at that strain) and never from the compared array's own maximum: a
near-zero signal (the kinetic energy of a quasi-static run, the platen shear of a frictionless
one) is round-off, and round-off differs between CPUs and XLA builds.
"""

from __future__ import annotations

import numpy as np


def elastic_stress_scale_pa(setup) -> float:
    """Plane-strain modulus x final axial strain (Pa): the stress the run is loaded to."""
    p = setup.params
    k, g = float(p.bulk_modulus_pa), float(p.shear_modulus_pa)
    e_plane = 4 * g * (k + g / 3) / (k + 4 * g / 3)
    return e_plane * float(setup.case["loading"]["final_strain"])


def curve_scales(setup) -> dict[str, float]:
    """Scale of each curve column (`io.CURVE_COLUMNS`), in the column's own unit."""
    strain = float(setup.case["loading"]["final_strain"])
    stress_pa = elastic_stress_scale_pa(setup)
    force_n_m = stress_pa * setup.model.width_m
    work_j_m = 0.5 * force_n_m * strain * setup.model.height_m  # elastic work to that strain
    return {
        "axial_strain": strain, "lateral_strain": strain,
        "axial_stress_MPa": stress_pa / 1e6,
        "time_s": float(setup.n_steps) * float(setup.params.dt_s),
        "top_force_N_per_m": force_n_m, "bottom_force_N_per_m": force_n_m,
        "kinetic_energy": work_j_m, "external_work": work_j_m,
        "tensile_failed": float(setup.particles.n), "shear_failed": float(setup.particles.n),
    }


def assert_curves_close(got: dict, want: dict, setup, rtol: float = 1e-9) -> None:
    """Every column of `got` within rtol x its physical scale of `want`."""
    for name, scale in curve_scales(setup).items():
        err = float(np.max(np.abs(np.asarray(got[name]) - np.asarray(want[name]))))
        assert err <= rtol * scale, (name, err / scale)


def assert_runs_close(got: tuple, want: tuple, setup, rtol: float = 1e-10) -> None:
    """Two `simulate` results (final State, Record) of one loaded run: stress, displacement,
    velocity, damage and the platen force within rtol x their scales, taken from `want`'s
    loading (its largest platen force and displacement, the platen speed; damage 1)."""
    (a, rec), (b, ref) = got, want
    force = float(np.max(np.abs(np.asarray(ref.top_force_n_m))))  # N/m, the loading's scale
    stress, speed = force / setup.model.width_m, float(setup.params.platen_speed_m_s)
    assert stress > 1e6  # loaded: the scales are physical
    disp = float(np.max(np.abs(np.asarray(ref.top_disp_m))))
    for name, x, y, scale in [
        ("sigma", a.sigma, b.sigma, stress), ("u", a.u, b.u, disp), ("v", a.v, b.v, speed),
        ("damage_cbrt", a.damage_cbrt, b.damage_cbrt, 1.0),
        ("top_force", rec.top_force_n_m, ref.top_force_n_m, force),
    ]:
        err = float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
        assert err <= rtol * scale, (name, err / scale)
