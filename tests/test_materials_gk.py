"""Grady-Kipp tensile damage on single material points: alpha, crack speed, safe rates, and the
analytic failure time at constant strain rate. No SPH."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.sph.materials import (
    crack_speed,
    damage_cbrt_rate,
    failure_time,
    gk_alpha,
    local_tensile_strain,
    material_point,
    max_principal,
    weaken,
)
from tests._materials_helpers import model, rock, stress


def test_alpha_and_crack_speed():
    m, k = 9.0, 1e32
    expect = 8 * math.pi * k * (m + 3) ** 2 / ((m + 1) * (m + 2))
    assert float(gk_alpha(jnp.asarray(32.0), jnp.asarray(m))) == pytest.approx(expect, rel=1e-12)
    p = rock()
    c_l = math.sqrt((3.31e9 + 4 * 2.5e9 / 3) / 2410.0)
    assert float(crack_speed(p)) == pytest.approx(0.4 * c_l, rel=1e-12)
    assert 0.4 * c_l == pytest.approx(664.0, abs=1.0)


def test_rate_is_safe_at_zero_and_in_compression_float32():
    p = rock(jnp.float32, weibull_log10_k=40.0)  # alpha ~ 1e41 would overflow float32
    eps = jnp.asarray([-1e-3, 0.0, 1e-35, 1e-4, 1e-3], jnp.float32)

    def total(q, e):
        return jnp.sum(damage_cbrt_rate(e, q, None) + damage_cbrt_rate(e, q, 50.0))

    gp, ge = jax.jit(jax.grad(total, argnums=(0, 1)))(p, eps)
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in [ge, *jax.tree_util.tree_leaves(gp)])
    assert bool(jnp.all(jnp.isfinite(damage_cbrt_rate(eps, p, 50.0))))
    hard = damage_cbrt_rate(eps, p, None)
    assert hard.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(hard)))
    assert float(hard[0]) == 0.0 and float(hard[1]) == 0.0
    m = 9.0
    alpha = 8 * math.pi * 1e40 * (m + 3) ** 2 / ((m + 1) * (m + 2))
    expect = crack_speed(p.astype(jnp.float64)) / 3 * alpha ** (1 / 3) * 1e-3 ** (m / 3)
    assert float(hard[4]) == pytest.approx(float(expect), rel=1e-4)


def test_smooth_rate_converges_to_hard():
    p = rock()
    eps = jnp.linspace(-5e-4, 1e-3, 301)
    hard = damage_cbrt_rate(eps, p, None)
    f = jax.jit(lambda e, s: damage_cbrt_rate(e, p, s))
    diffs = [float(jnp.mean(jnp.abs(f(eps, s) - hard))) for s in (10.0, 100.0, 1000.0)]
    assert diffs[0] > diffs[1] > diffs[2]
    assert diffs[2] < 1e-3 * float(jnp.max(hard))


def test_local_strain_equals_paper_form_on_damaged_stress():
    p = rock()
    sig_m = stress(6e6, 2e6, 1e6, 1.5e6)  # tensile mean
    d = jnp.asarray(0.4)
    paper = max_principal(weaken(sig_m, d)) / ((1 - d) * p.youngs_modulus_pa)
    assert float(local_tensile_strain(sig_m, p)) == pytest.approx(float(paper), rel=1e-12)
    assert float(local_tensile_strain(stress(-5e6, -1e6, 0.0, -2e6), p)) == 0.0


def test_failure_time_by_direct_integration():
    """eps_local = rate * t through damage_cbrt_rate, midpoint rule; D^(1/3) reaches 1 at t_f."""
    p = rock()
    rate = 10.0
    t_f = float(failure_time(jnp.asarray(rate), p))
    assert 1e-5 < t_f < 1e-3
    n = 4000
    dt = 1.5 * t_f / n
    t_mid = (jnp.arange(n) + 0.5) * dt
    dcbrt = np.asarray(jax.jit(lambda t: jnp.cumsum(dt * damage_cbrt_rate(rate * t, p)))(t_mid))
    k = int(np.argmax(dcbrt >= 1.0))
    t_cross = (k + (1.0 - dcbrt[k - 1]) / (dcbrt[k] - dcbrt[k - 1])) * dt
    assert t_cross == pytest.approx(t_f, rel=1e-3)
    # the closed form inverts the integral: D^(1/3) = (t / t_f)^((m + 3) / 3)
    np.testing.assert_allclose(
        dcbrt[: n // 2], ((np.arange(1, n // 2 + 1) * dt) / t_f) ** 4, rtol=2e-3, atol=1e-9
    )


def test_failure_time_through_constitutive_update_uniaxial_strain():
    """Uniaxial tensile strain along x: local strain rate (K + 4G/3) / E * rate."""
    p = rock()
    rate = 10.0
    eps_rate_local = rate * (p.bulk_modulus_pa + 4 * p.shear_modulus_pa / 3) / p.youngs_modulus_pa
    t_f = float(failure_time(eps_rate_local, p))
    n = 1500
    grad_v = jnp.asarray([[rate, 0.0], [0.0, 0.0]])
    out = material_point(model(), p, grad_v, n, 1.5 * t_f / n)
    dcbrt = out["damage"] ** (1 / 3)
    t_fail = float(out["time"][int(jnp.argmax(dcbrt >= 1.0))])
    assert t_fail == pytest.approx(t_f, rel=1e-2)
    # matrix stress keeps the elastic uniaxial-strain response; the weakened stress falls
    np.testing.assert_allclose(
        out["sigma_matrix"][:, 0],
        (p.bulk_modulus_pa + 4 * p.shear_modulus_pa / 3) * rate * out["time"],
        rtol=1e-9,
    )
    assert float(out["sigma"][-1, 0]) == pytest.approx(0.0, abs=1e-6)
    assert float(out["eps_p"][-1]) == 0.0  # tensile mean: DP stays out (paper mode)
    assert int(out["fail_mode"][-1]) == 1
