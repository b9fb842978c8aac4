"""Drucker-Prager on single material points: return map, tension modes, softening, the
plane-strain uniaxial limit stress and its gradient. No SPH."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.sph.materials import (
    dp_constants,
    plane_strain_ucs,
    softened_cohesion,
    tension_cap,
    uniaxial_plane_strain_point,
    xi,
)
from rocksph_jax.sph.materials import return_map as _return_map
from tests._materials_helpers import (
    N,
    model,
    np_deviator,
    np_dp,
    np_invariants,
    np_yield,
    perfectly_plastic,
    random_stresses,
    rock,
    stress,
    tile_rows,
    yielding_compressive,
)

PHI = math.radians(45.0)
ALPHA, K_C = np_dp(PHI, 15e6)
return_map = jax.jit(_return_map, static_argnames=("tension", "sharpness"))


def np_sqrt_j2(sig):
    return np.sqrt(np_invariants(sig)[1])


def test_constants_of_table1_rock():
    alpha, k_c = dp_constants(PHI, 15e6)
    assert float(alpha) == pytest.approx(1 / math.sqrt(21), rel=1e-12)
    assert float(k_c) == pytest.approx(45e6 / math.sqrt(21), rel=1e-12)
    assert float(xi(PHI)) == pytest.approx(6 * math.cos(PHI) / (math.sqrt(3) * (3 - math.sin(PHI))))


def test_return_puts_stress_on_the_cone_and_keeps_i1_for_psi_zero():
    p = rock()
    sig = yielding_compressive()
    new, eps_p, d_lambda = map(np.asarray, return_map(sig, jnp.zeros(N), p))
    np.testing.assert_allclose(np_yield(new, ALPHA, K_C), 0.0, atol=1e-9 * K_C)
    np.testing.assert_allclose(np_invariants(new)[0], np_invariants(sig)[0], rtol=1e-12)
    # d_lambda from the scaling, eps_p from eq. 21
    np.testing.assert_allclose(d_lambda, (np_sqrt_j2(sig) - np_sqrt_j2(new)) / 2.5e9, rtol=1e-10)
    np.testing.assert_allclose(eps_p, float(xi(PHI)) * d_lambda, rtol=1e-12)
    assert np.all(d_lambda > 0)
    # the deviator is scaled, its direction kept
    ratio = np_deviator(new)[1] / np_deviator(sig)[1]
    np.testing.assert_allclose(ratio, ratio[:, :1] * np.ones((1, 4)), rtol=1e-8)


def test_elastic_states_are_untouched():
    p = rock()
    sig = random_stresses(scale=3e6, seed=3) - jnp.asarray([5e6, 5e6, 0.0, 5e6])
    assert np.all(np_yield(sig, ALPHA, K_C) < 0)
    new, _, d_lambda = return_map(sig, jnp.zeros(N), p)
    np.testing.assert_allclose(new, sig, rtol=1e-14)
    np.testing.assert_array_equal(d_lambda, 0.0)


def test_dilatancy_shifts_i1():
    p = rock(dilatancy_angle_rad=math.radians(20.0))
    sig = yielding_compressive()
    new, _, d_lambda = map(np.asarray, return_map(sig, jnp.zeros(N), p))
    alpha_psi, _ = np_dp(math.radians(20.0), 1.0)
    np.testing.assert_allclose(np_yield(new, ALPHA, K_C), 0.0, atol=1e-9 * K_C)
    shift = np_invariants(new)[0] - np_invariants(sig)[0]
    np.testing.assert_allclose(shift, -9 * 3.31e9 * alpha_psi * d_lambda, rtol=1e-10)
    assert np.all(shift < 0)
    expect = np_yield(sig, ALPHA, K_C) / (2.5e9 + 9 * 3.31e9 * ALPHA * alpha_psi)
    np.testing.assert_allclose(d_lambda, expect, rtol=1e-10)


def test_tension_cap_and_paper_mode():
    p = rock()
    apex = K_C / ALPHA  # 45 MPa
    # rows: beyond the apex (2), on the cone with 0 < I1 < apex (1)
    rows = np.array([[40e6, 30e6, 5e6, 20e6], [60e6, 60e6, 0.0, 60e6], [12e6, -2e6, 6e6, 2e6]])
    assert np.all(np_invariants(rows)[0] > 0) and np.all(np_yield(rows, ALPHA, K_C) > 0)
    sig = tile_rows(rows)
    paper, _, dl = return_map(sig, jnp.zeros(N), p, tension="paper")
    np.testing.assert_allclose(paper, sig, rtol=1e-14)  # tensile mean: left to Grady-Kipp
    np.testing.assert_array_equal(dl, 0.0)
    cap = np.asarray(return_map(sig, jnp.zeros(N), p, tension="cap")[0])[:3]
    np.testing.assert_allclose(np_invariants(cap[:2])[0], apex, rtol=1e-12)
    np.testing.assert_allclose(np_sqrt_j2(cap[:2]), 0.0, atol=1e-6)
    np.testing.assert_allclose(np_invariants(cap[2])[0], np_invariants(rows[2])[0], rtol=1e-12)
    np.testing.assert_allclose(np_yield(cap[2], ALPHA, K_C), 0.0, atol=1e-9 * K_C)
    assert float(tension_cap(jnp.asarray(100e6), 0.0, K_C, K_C)) == 100e6  # phi = 0: no apex


def test_softening_lowers_strength_by_the_cohesion_ratio():
    p = rock()
    eps_t = 3e-3
    c = softened_cohesion(jnp.asarray([0.0, 0.5 * eps_t, eps_t, 3 * eps_t]), p)
    np.testing.assert_allclose(c, [15e6, 8.25e6, 1.5e6, 1.5e6], rtol=1e-12)
    sig = yielding_compressive()
    i1 = np_invariants(sig)[0]
    q0 = np_sqrt_j2(return_map(sig, jnp.zeros(N), p)[0]) + ALPHA * i1
    qr = np_sqrt_j2(return_map(sig, jnp.full(N, 2 * eps_t), p)[0]) + ALPHA * i1
    np.testing.assert_allclose(qr / q0, 1.5e6 / 15e6, rtol=1e-10)  # the k_c ratio
    ratio = plane_strain_ucs(p, p.residual_cohesion_pa) / plane_strain_ucs(p)
    assert float(ratio) == pytest.approx(0.1)


def test_plane_strain_ucs_formula():
    assert float(plane_strain_ucs(perfectly_plastic())) / 1e6 == pytest.approx(56.87, abs=0.01)
    assert float(plane_strain_ucs(rock())) == pytest.approx(2 * K_C / (1 - 3 * ALPHA))
    assoc = rock(dilatancy_angle_rad=PHI)  # associated: plane-strain DP matches Mohr-Coulomb
    mc = 2 * 15e6 * math.cos(PHI) / (1 - math.sin(PHI))
    assert float(plane_strain_ucs(assoc)) == pytest.approx(mc, rel=1e-12)


@pytest.mark.parametrize("psi_deg", [0.0, 20.0])
def test_uniaxial_point_reaches_plane_strain_ucs(psi_deg):
    p = perfectly_plastic(dilatancy_angle_rad=math.radians(psi_deg))
    out = uniaxial_plane_strain_point(model(damage=False), p, -1.0, 500, 2e-4)  # to 10 % strain
    limit = -float(out["axial_stress_pa"][-1])
    assert limit == pytest.approx(float(plane_strain_ucs(p)), rel=1e-2)
    assert float(jnp.max(jnp.abs(out["sigma"][:, 0]))) < 1e-3 * limit  # lateral stress ~ 0
    if psi_deg == 0.0:
        assert limit / 1e6 == pytest.approx(56.9, abs=0.6)
    # elastic start: slope = plane-strain modulus
    e, s = -np.asarray(out["axial_strain"][:5]), -np.asarray(out["axial_stress_pa"][:5])
    assert (s[4] - s[0]) / (e[4] - e[0]) == pytest.approx(6.2367e9, rel=1e-3)


def test_softening_point_falls_to_residual_strength():
    p = rock()
    out = uniaxial_plane_strain_point(model(damage=False), p, -1.0, 500, 2e-4)
    stress_c = -np.asarray(out["axial_stress_pa"])
    residual = float(plane_strain_ucs(p, p.residual_cohesion_pa))
    assert stress_c[-1] == pytest.approx(residual, rel=2e-2)
    assert stress_c.max() < float(plane_strain_ucs(p))


def test_gradient_of_limit_stress_wrt_cohesion_is_finite():
    m = model(damage=False)
    base = perfectly_plastic()

    def limit(c):
        p = base.replace(cohesion_pa=c, residual_cohesion_pa=c)
        out = uniaxial_plane_strain_point(m, p, -1.0, 500, 2e-4, newton_iters=1)
        return -out["axial_stress_pa"][-1]

    g = float(jax.grad(limit)(jnp.asarray(15e6)))
    assert math.isfinite(g)
    # S is linear in c: dS/dc = S / c
    assert g == pytest.approx(float(plane_strain_ucs(base)) / 15e6, rel=1e-2)


def test_float32_return_and_gradients_at_zero_and_hydrostatic_states():
    p = rock(jnp.float32)
    sig = yielding_compressive().astype(jnp.float32)
    pts = jnp.stack(
        [
            stress(dtype=jnp.float32),
            stress(-3e6, -3e6, 0, -3e6, jnp.float32),
            stress(80e6, 80e6, 0, 80e6, jnp.float32),
        ]
    )
    sig = sig.at[:3].set(pts)

    def f(s):
        total, outs = 0.0, []
        for tension in ("paper", "cap"):
            for sharp in (None, 30.0):
                out, e, _ = _return_map(
                    s, jnp.zeros(N, s.dtype), p, tension=tension, sharpness=sharp
                )
                total = total + jnp.sum(out) / 1e6 + jnp.sum(e)
                outs.append(out)
        return total, outs[0]

    g, new = jax.jit(jax.grad(f, has_aux=True))(sig)
    assert g.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(g)))
    assert new.dtype == jnp.float32
    np.testing.assert_allclose(np_yield(new[3:], ALPHA, K_C) / K_C, 0.0, atol=1e-5)


def test_smooth_return_converges_to_hard():
    p = rock()
    sig = random_stresses(scale=60e6, seed=5)
    eps = jnp.linspace(0.0, 5e-3, N)
    for tension in ("paper", "cap"):
        hard, e_hard, _ = return_map(sig, eps, p, tension=tension)
        smooth_map = jax.jit(
            lambda s, e, sharp, t=tension: _return_map(s, e, p, tension=t, sharpness=sharp)
        )  # sharpness traced: one compile
        diffs = []
        for sharp in (10.0, 100.0, 1000.0):
            soft, e_soft, _ = smooth_map(sig, eps, sharp)
            diffs.append(
                float(jnp.mean(jnp.abs(soft - hard))) / 15e6
                + float(jnp.mean(jnp.abs(e_soft - e_hard))) / 3e-3
            )
        assert diffs[0] > diffs[1] > diffs[2], (tension, diffs)
        assert diffs[2] < 1e-2
    hard_c = softened_cohesion(eps, p)
    soft_c = jax.jit(lambda s: softened_cohesion(eps, p, s))
    diffs = [float(jnp.max(jnp.abs(soft_c(s) - hard_c))) for s in (10.0, 100.0, 1000.0)]
    assert diffs[0] > diffs[1] > diffs[2]
