"""Coupled Grady-Kipp + Drucker-Prager update on material points: weakening, the coupling order,
failure-mode bookkeeping, the damage diagnostic, smooth switches and safe gradients. No SPH."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.materials import (
    constitutive_update,
    damage_diagnostic,
    deviator,
    dp_constants,
    invariants,
    jaumann_rate,
    return_map,
    softened_cohesion,
    sqrt_j2,
    uniaxial_plane_strain_point,
    weaken,
    yield_function,
)
from tests._materials_helpers import model, random_stresses, rock, stress

update = jax.jit(constitutive_update, static_argnums=0)
N = 64


def inputs(n=N, dtype=jnp.float64, seed=0, damage=0.3):
    sig = random_stresses(n, scale=60e6, seed=seed, dtype=dtype)
    grad_v = jnp.asarray(np.random.default_rng(seed).normal(0, 5.0, (n, 2, 2)), dtype)
    eps_p = jnp.linspace(0.0, 4e-3, n, dtype=dtype)
    dcbrt = jnp.full((n,), damage ** (1 / 3), dtype)
    return sig, eps_p, dcbrt, jnp.zeros((n,), jnp.int32), grad_v


def test_weaken_keeps_compressive_mean_and_scales_the_rest():
    d = jnp.asarray([0.0, 0.5, 1.0])
    comp = jnp.tile(stress(-30e6, -10e6, 4e6, -14e6), (3, 1))
    tens = jnp.tile(stress(8e6, 2e6, -1e6, 5e6), (3, 1))
    for sig in (comp, tens):
        mean, s = deviator(sig)
        mean_w, s_w = deviator(weaken(sig, d))
        np.testing.assert_allclose(s_w, (1 - d)[:, None] * s, atol=1e-6)
        expect = mean if float(mean[0]) < 0 else (1 - d) * mean
        np.testing.assert_allclose(mean_w, expect, rtol=1e-12)
    np.testing.assert_allclose(weaken(comp, jnp.zeros(3)), comp, rtol=1e-14)
    # smooth twin: p_eff(0) = 0 exactly, and it converges to the hard one
    zero = jnp.zeros((1, 4))
    assert float(jnp.max(jnp.abs(weaken(zero, jnp.ones(1), 10.0)))) == 0.0
    sig = random_stresses(200, scale=20e6, seed=2)
    dd = jnp.linspace(0, 1, 200)
    hard = weaken(sig, dd)
    f = jax.jit(lambda s, k: weaken(s, dd, k))
    diffs = [float(jnp.mean(jnp.abs(f(sig, k) - hard))) for k in (10.0, 100.0, 1000.0)]
    assert diffs[0] > diffs[1] > diffs[2]


def test_plasticity_only_update_is_elastic_trial_plus_return_map():
    p = rock(dilatancy_angle_rad=math.radians(10.0))
    sig, eps_p, dcbrt, fail, grad_v = inputs()
    dt = 1e-4
    for tension in ("paper", "cap"):
        m = model(damage=False, tension=tension)
        new, eff, e_new, d_new, _ = update(m, p, sig, eps_p, dcbrt, fail, grad_v, dt)
        trial = sig + dt * jaumann_rate(sig, grad_v, p.bulk_modulus_pa, p.shear_modulus_pa)
        ref, e_ref, _ = return_map(trial, eps_p, p, tension=tension)
        np.testing.assert_allclose(new, ref, rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(e_new, e_ref, rtol=1e-12)
        np.testing.assert_array_equal(eff, new)
        np.testing.assert_array_equal(d_new, dcbrt)
    m = model(damage=False, plasticity=False)
    new, eff, e_new, _, _ = update(m, p, sig, eps_p, dcbrt, fail, grad_v, dt)
    np.testing.assert_allclose(new, trial, rtol=1e-14)
    np.testing.assert_array_equal(e_new, eps_p)


def test_switched_off_physics_is_not_traced():
    p = rock()
    args = inputs(8)

    def size(**flags):
        jaxpr = jax.make_jaxpr(lambda *a: constitutive_update(model(**flags), p, *a, 1e-6))
        return len(str(jaxpr(*args)))

    bare = size(plasticity=False, damage=False)
    assert bare < size(plasticity=True, damage=False) < size(plasticity=True, damage=True)
    assert bare < size(plasticity=False, damage=True)


@pytest.mark.parametrize("psi_deg", [0.0, 15.0])
def test_coupled_return_puts_weakened_stress_on_the_cone(psi_deg):
    """The yield function of the WEAKENED stress is zero after the update (compressive means)."""
    p = rock(dilatancy_angle_rad=math.radians(psi_deg))
    sig, eps_p, dcbrt, fail, grad_v = inputs(256, seed=4)
    sig = sig - jnp.asarray([30e6, 30e6, 0.0, 30e6])  # mostly compressive means
    new, eff, e_new, d_new, _ = update(model(), p, sig, eps_p, dcbrt, fail, 0 * grad_v, 0.0)
    d = d_new**3
    alpha, _ = dp_constants(p.friction_angle_rad, 1.0)
    k_c = dp_constants(p.friction_angle_rad, softened_cohesion(eps_p, p))[1]
    f_trial = yield_function(weaken(sig, d), alpha, k_c)
    f_new = yield_function(eff, alpha, k_c)
    np.testing.assert_allclose(eff, weaken(new, d), rtol=1e-12, atol=1e-6)
    yielded = np.asarray((f_trial > 0) & (invariants(weaken(sig, d))[0] < 0))
    assert yielded.sum() > 20
    np.testing.assert_allclose(f_new[yielded], 0.0, atol=1e-8 * 15e6)
    assert bool(jnp.all(e_new[yielded] > eps_p[yielded]))
    np.testing.assert_allclose(new[~yielded], sig[~yielded], rtol=1e-12, atol=1e-6)
    # the deviator scale is shared: s_eff / s_m = (1 - D) r, the same for all components
    if psi_deg == 0.0:
        np.testing.assert_allclose(invariants(new)[0], invariants(sig)[0], rtol=1e-12)


def test_cap_mode_caps_the_matrix_mean_at_the_apex():
    p = rock()
    sig = jnp.stack([stress(60e6, 50e6, 3e6, 55e6), stress(-20e6, -5e6, 2e6, -10e6)] * 2)
    dcbrt = jnp.asarray([0.0, 0.5, 0.0, 0.5])
    args = (jnp.zeros(4), dcbrt, jnp.zeros(4, jnp.int32), jnp.zeros((4, 2, 2)), 0.0)
    new, eff, _, _, _ = update(model(tension="cap"), p, sig, *args)
    alpha, k_c = dp_constants(p.friction_angle_rad, p.cohesion_pa)
    assert float(invariants(new)[0][0]) == pytest.approx(float(k_c / alpha), rel=1e-12)
    assert float(sqrt_j2(new)[0]) == pytest.approx(0.0, abs=1e-3)
    paper, _, _, _, _ = update(model(tension="paper"), p, sig, *args)
    np.testing.assert_allclose(paper[0], sig[0], rtol=1e-14)  # tensile mean: left to GK


def test_fail_mode_first_mechanism_and_never_overwritten():
    p = rock()
    # shear: softening uniaxial compression marks 2 once eps_p >= eps_t / 2
    out = uniaxial_plane_strain_point(model(damage=False), p, -1.0, 500, 2e-4)
    first = int(jnp.argmax(out["fail_mode"] > 0))
    assert int(out["fail_mode"][-1]) == 2
    assert float(out["eps_p"][first]) >= 0.5 * float(p.softening_threshold)
    assert float(out["eps_p"][first - 1]) < 0.5 * float(p.softening_threshold)
    # never overwritten: a tensile-marked particle that now yields in shear stays 1
    sig = jnp.stack([stress(-80e6, -5e6, 10e6, -30e6)] * 3 + [stress()])
    eps_p = jnp.asarray([2e-3, 2e-3, 0.0, 0.0])
    dcbrt = jnp.asarray([0.0, 0.0, 0.0, 0.79])  # 0.79^3 < 0.5
    fail = jnp.asarray([1, 0, 2, 0], jnp.int32)
    _, _, e_new, _, f_new = update(model(), p, sig, eps_p, dcbrt, fail, jnp.zeros((4, 2, 2)), 0.0)
    assert f_new.dtype == jnp.int32
    np.testing.assert_array_equal(f_new, [1, 2, 2, 0])
    # tensile: D >= 0.5
    dcbrt = jnp.asarray([0.79, 0.80, 0.0, 0.0])  # 0.79^3 < 0.5 < 0.8^3
    *_, f_t = update(model(), p, jnp.zeros((4, 4)), jnp.zeros(4), dcbrt,
                     jnp.zeros(4, jnp.int32), jnp.zeros((4, 2, 2)), 0.0)
    np.testing.assert_array_equal(f_t, [0, 1, 0, 0])


def test_damage_diagnostic():
    d = jnp.asarray([0.0, 0.2, 0.9])
    np.testing.assert_allclose(damage_diagnostic(jnp.zeros(3), d), d)
    np.testing.assert_allclose(damage_diagnostic(jnp.asarray([0.0, 1e-3, 2e-3]), d),
                               [0.0, 0.7, 1.0])
    g = jax.grad(lambda e: jnp.sum(damage_diagnostic(e, d)))(jnp.zeros(3))
    assert bool(jnp.all(jnp.isfinite(g)))


@pytest.mark.parametrize(
    ("dtype", "tension", "sharp"), [(jnp.float32, "cap", 20.0), (jnp.float64, "paper", None)]
)
def test_gradients_finite_from_rest_and_at_full_damage(dtype, tension, sharp):
    p = rock(dtype)
    sig = jnp.zeros((4, 4), dtype).at[2:].set(jnp.asarray([-5e6, -5e6, 0, -5e6], dtype))
    dcbrt = jnp.asarray([0.0, 1.0, 1.0, 0.0], dtype)
    grad_v = jnp.tile(jnp.asarray([[1.0, 2.0], [-0.5, -1.0]], dtype), (4, 1, 1))
    m = model(tension=tension, sharpness=sharp)

    def f(q, s):
        out = constitutive_update(m, q, s, jnp.zeros(4, dtype), dcbrt, jnp.zeros(4, jnp.int32),
                                  grad_v, 1e-5)
        return sum(jnp.sum(o) for o in out[:4]) / 1e6

    gp, gs = jax.jit(jax.grad(f, argnums=(0, 1)))(p, sig)
    assert gs.dtype == dtype
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in [gs, *jax.tree_util.tree_leaves(gp)])


def test_smooth_update_converges_to_hard():
    p = rock(dilatancy_angle_rad=math.radians(10.0))
    sig, eps_p, _, fail, grad_v = inputs(256, seed=7)
    dcbrt = jnp.linspace(0.0, 1.0, 256)
    for tension in ("paper",):  # 'cap' switches: test_materials_dp (return_map)
        hard = update(model(tension=tension), p, sig, eps_p, dcbrt, fail, grad_v, 1e-5)
        diffs = []
        for sharp in (10.0, 100.0, 1000.0):
            soft = update(model(tension=tension, sharpness=sharp), p, sig, eps_p, dcbrt, fail,
                          grad_v, 1e-5)
            diffs.append(float(jnp.mean(jnp.abs(soft[1] - hard[1]))) / 15e6
                         + float(jnp.mean(jnp.abs(soft[2] - hard[2]))) / 3e-3)
        assert diffs[0] > diffs[1] > diffs[2], (tension, diffs)


def test_vmap_over_params_batch():
    sig, eps_p, dcbrt, fail, grad_v = inputs(4)
    cohesions = jnp.asarray([10e6, 15e6, 20e6])
    batch = jax.vmap(lambda c: rock().replace(cohesion_pa=c))(cohesions)
    m = model()
    out = jax.vmap(lambda q: constitutive_update(m, q, sig, eps_p, dcbrt, fail, grad_v, 1e-5))(
        batch)
    for i, c in enumerate((10e6, 15e6, 20e6)):
        one = update(m, rock(cohesion_pa=c), sig, eps_p, dcbrt, fail, grad_v, 1e-5)
        np.testing.assert_allclose(out[1][i], one[1], rtol=1e-12, atol=1e-6)
