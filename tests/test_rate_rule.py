"""Rate dependence of the two tensile damage forms at a single material point.

The paper's continuum Grady-Kipp strength grows like rate^(3/(m+3)) at every rate
(tests/test_calibration_tensile.py); the flaw form (material.heterogeneity = "weibull") has a
strength set by the particle's activation strain, E eps_act, once the crack's growth time R_s / c_g
is short against the loading time: `flaws.point_strength_pa` gives the exact peak of one particle
pulled at a constant local strain rate, checked here against the plane-strain point driver with
the explicit damage update of the solver (first order in dt)."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from calibration import tensile
from rocksph_jax.sph.materials import crack_speed, uniaxial_plane_strain_point
from rocksph_jax.sph.materials.flaws import particle_volume_m3, point_strength_pa
from tests._materials_helpers import model, rock

EPS_ACT = 1e-3  # the activation strain the draw is chosen for


def _setup():
    p = rock(weibull_log10_k=33.0, weibull_m=9.0, cohesion_pa=1e9, residual_cohesion_pa=1e9)
    mdl = model(plasticity=False, heterogeneity="weibull")
    # ln E = m ln eps_act + ln k + ln V puts this particle's threshold at EPS_ACT exactly
    log_draw = 9.0 * math.log(EPS_ACT) + 33.0 * math.log(10.0) + math.log(particle_volume_m3(mdl))
    K, G = float(p.bulk_modulus_pa), float(p.shear_modulus_pa)
    nu = (3 * K - 2 * G) / (2 * (3 * K + G))
    r = float(crack_speed(p)) / (0.5 * mdl.dx_m)  # D^(1/3) growth rate once active, 1/s
    return p, mdl, jnp.asarray([log_draw]), nu, r


def _point_peak(a: float, steps_per_growth_time: int) -> tuple[float, float]:
    """Peak sigma_yy of the point driven at local rate with r t_a = a, started at 0.998 eps_act;
    and the analytic strength."""
    p, mdl, draw, nu, r = _setup()
    E = float(p.youngs_modulus_pa)
    local_rate = r * EPS_ACT / a
    t_a = EPS_ACT / local_rate
    start = 0.998 * EPS_ACT  # elastic plane-strain state at that local strain (sigma_xx = 0)
    sigma0 = jnp.asarray([0.0, E * start, 0.0, nu * E * start])
    dt = 1.0 / (r * steps_per_growth_time)
    n = int((0.002 * t_a + 2.0 / r) / dt)
    out = uniaxial_plane_strain_point(mdl, p, local_rate * (1 - nu**2), n, dt, sigma0=sigma0,
                                      flaw_log_draw=draw)
    expect = float(point_strength_pa(EPS_ACT, E, r, local_rate))
    return float(np.max(np.asarray(out["axial_stress_pa"]))), expect


@pytest.mark.parametrize("a", [1.0, 30.0, 1000.0])
def test_flaw_point_strength_matches_the_driver(a):
    """The driver's peak approaches the formula as dt falls (the explicit update's error: 0.5 %
    at a = 1 with dt = 1 / (100 r)) and lies within 0.1 % of it at dt = 1 / (1600 r). What is
    left at a = 1 (0.034 %) is the lateral coupling of the damaged point, which the formula's
    uniaxial carried stress E eps (1 - D) leaves out."""
    errs = []
    for k in (100, 1600):
        got, expect = _point_peak(a, k)
        errs.append(got / expect - 1.0)
    assert abs(errs[1]) < 1e-3
    assert abs(errs[1]) <= abs(errs[0])


def test_flaw_strength_stops_depending_on_rate_continuum_does_not():
    """Local strain rates 2e-5 /s (a lab's) and 2 /s (a simulation's): the flaw particle's
    strength is E eps_act to 1e-10 and 3e-5 (a = r t_a = 6.6e7 and 660 at dx 1 mm); the
    continuum strength at the same m changes by 1e5^(3/12) = 17.8x."""
    p, _, _, _, r = _setup()
    E = float(p.youngs_modulus_pa)
    lab, sim = 2e-5, 2.0
    for rate, tol in ((lab, 1e-10), (sim, 3e-5)):
        assert 0 <= float(point_strength_pa(EPS_ACT, E, r, rate)) / (E * EPS_ACT) - 1 < tol
    # above r eps_act the growth time dominates and the flaw form becomes rate dependent too
    fast = float(point_strength_pa(EPS_ACT, E, r, 10 * r * EPS_ACT))
    assert fast / (E * EPS_ACT) > 2.0
    s_lab, s_sim = (float(tensile.strength_pa(p.weibull_log10_k, p.weibull_m, E, crack_speed(p),
                                              rate)) for rate in (lab, sim))
    assert s_sim / s_lab == pytest.approx((sim / lab) ** (3 / 12), rel=1e-9)


def test_point_strength_excess_follows_the_slow_limit():
    """sigma_t / (E eps_act) - 1 -> 2 / (3 sqrt(3) a^(3/2)) for a = r t_a >> 1 (docstring)."""
    r, E = 6.6e5, 6e9
    for a in (1e2, 1e3, 1e4):
        rate = r * EPS_ACT / a
        excess = float(point_strength_pa(EPS_ACT, E, r, rate)) / (E * EPS_ACT) - 1
        assert excess == pytest.approx(2 / (3 * math.sqrt(3) * a**1.5), rel=3 / math.sqrt(a))


def _ke_curve(ke_fraction: float) -> dict[str, np.ndarray]:
    """A linear curve to a peak at 0.3 % strain, then a drop, with kinetic energy a fixed
    fraction of the external work (the work of the stress, J/m per metre)."""
    e = np.linspace(0.0, 0.006, 601)
    s = np.where(e <= 0.003, 6e3 * e, np.maximum(18.0 - 1e4 * (e - 0.003), 3.0))
    w = np.concatenate([[0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * np.diff(e))]) * 1e6 * 0.005
    return {"axial_strain": e, "axial_stress_MPa": s, "lateral_strain": -0.2 * e,
            "kinetic_energy": ke_fraction * w, "external_work": w,
            "time_s": e / 2.0, "tensile_failed": np.zeros_like(e), "shear_failed": np.zeros_like(e)}


@pytest.mark.parametrize("fraction, quasi", [(0.005, True), (0.05, False)])
def test_summary_flags_a_run_whose_peak_carries_inertia(fraction, quasi):
    from rocksph_jax.report.metrics import QUASI_STATIC_KE_FRACTION, run_summary

    out = run_summary(_ke_curve(fraction))
    assert out["max_ke_over_work_pre_peak"] == pytest.approx(fraction, rel=1e-9)
    assert out["quasi_static"] is quasi
    assert (fraction <= QUASI_STATIC_KE_FRACTION) is quasi
