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
