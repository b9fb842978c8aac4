"""Coupled Grady-Kipp + Drucker-Prager update on material points: weakening, the coupling order,
failure-mode bookkeeping, the damage diagnostic, smooth switches and safe gradients. No SPH."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.sph.materials import (
    constitutive_update,
    damage_diagnostic,
    jaumann_rate,
    return_map,
    softened_cohesion,
    uniaxial_plane_strain_point,
    weaken,
)
from tests._materials_helpers import (
    N,
    model,
    np_deviator,
    np_dp,
    np_invariants,
    np_yield,
    random_stresses,
    rock,
    tile_rows,
)

update = jax.jit(constitutive_update, static_argnums=0)
weaken_j = jax.jit(weaken, static_argnums=2)
ALPHA, K_C = np_dp(math.radians(45.0), 15e6)


def inputs(dtype=jnp.float64, seed=0, damage=0.3):
    """(sigma, eps_p, damage_cbrt, fail_mode, grad_v) for N particles."""
    sig = random_stresses(scale=60e6, seed=seed, dtype=dtype)
    grad_v = jnp.asarray(np.random.default_rng(seed).normal(0, 5.0, (N, 2, 2)), dtype)
    eps_p = jnp.linspace(0.0, 4e-3, N, dtype=dtype)
    dcbrt = jnp.full((N,), damage ** (1 / 3), dtype)
    return sig, eps_p, dcbrt, jnp.zeros((N,), jnp.int32), grad_v


def still(sig, eps_p=None, dcbrt=None, fail=None):
    """Arguments for a zero-length step (dt = 0, no velocity gradient): the update of sig alone."""
    z = jnp.zeros(N)
    return (
        sig,
        z if eps_p is None else eps_p,
        z if dcbrt is None else dcbrt,
        jnp.zeros(N, jnp.int32) if fail is None else fail,
        jnp.zeros((N, 2, 2)),
        0.0,
    )


def test_weaken_keeps_compressive_mean_and_scales_the_rest():
    rows = np.array([[-30e6, -10e6, 4e6, -14e6], [8e6, 2e6, -1e6, 5e6]])
    sig = tile_rows(rows)
    d = jnp.linspace(0.0, 1.0, N)
    mean, s = np_deviator(sig)
    mean_w, s_w = np_deviator(weaken_j(sig, d, None))
    np.testing.assert_allclose(s_w, (1 - np.asarray(d))[:, None] * s, atol=1e-6)
    np.testing.assert_allclose(
        mean_w, np.where(mean < 0, mean, (1 - np.asarray(d)) * mean), rtol=1e-12
    )
    np.testing.assert_allclose(weaken_j(sig, jnp.zeros(N), None), sig, rtol=1e-14)
    # smooth twin: p_eff(0) = 0 exactly, and it converges to the hard one
    assert float(jnp.max(jnp.abs(weaken(jnp.zeros((1, 4)), jnp.ones(1), 10.0)))) == 0.0
    sig = random_stresses(scale=20e6, seed=2)
    hard = weaken_j(sig, d, None)
    soft = jax.jit(lambda s, k: weaken(s, d, k))
    diffs = [float(jnp.mean(jnp.abs(soft(sig, k) - hard))) for k in (10.0, 100.0, 1000.0)]
    assert diffs[0] > diffs[1] > diffs[2]


def test_plasticity_only_update_is_elastic_trial_plus_return_map():
    p = rock(dilatancy_angle_rad=math.radians(10.0))
    sig, eps_p, dcbrt, fail, grad_v = inputs()
    dt = 1e-4
    trial = sig + dt * jaumann_rate(sig, grad_v, p.bulk_modulus_pa, p.shear_modulus_pa)
    for tension in ("paper", "cap"):
        m = model(damage=False, tension=tension)
        new, eff, e_new, d_new, _ = update(m, p, sig, eps_p, dcbrt, fail, grad_v, dt)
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
    args = inputs()[:-1]

    def size(**flags):
        def fn(*a):
            return constitutive_update(model(**flags), p, *a, jnp.zeros((N, 2, 2)), 1e-6)

        return len(jax.make_jaxpr(fn)(*args).eqns)

    bare = size(plasticity=False, damage=False)
    assert bare < size(plasticity=True, damage=False) < size(plasticity=True, damage=True)
    assert bare < size(plasticity=False, damage=True)


@pytest.mark.parametrize("psi_deg", [0.0, 15.0])
def test_coupled_return_puts_weakened_stress_on_the_cone(psi_deg):
    """The yield function of the WEAKENED stress is zero after the update (compressive means)."""
    p = rock(dilatancy_angle_rad=math.radians(psi_deg))
    sig, eps_p, _, _, _ = inputs(seed=4)
    sig = sig - jnp.asarray([30e6, 30e6, 0.0, 30e6])  # mostly compressive means
    dcbrt = jnp.linspace(0.0, 0.95, N)
    new, eff, e_new, d_new, _ = map(np.asarray, update(model(), p, *still(sig, eps_p, dcbrt)))
    d = d_new**3
    k_c = np_dp(math.radians(45.0), np.asarray(softened_cohesion(eps_p, p)))[1]
    weak_trial = np.asarray(weaken_j(sig, jnp.asarray(d), None))
    np.testing.assert_allclose(eff, weaken_j(jnp.asarray(new), jnp.asarray(d), None), atol=1e-6)
    yielded = (np_yield(weak_trial, ALPHA, k_c) > 0) & (np_invariants(weak_trial)[0] < 0)
    assert 10 < yielded.sum() < N
    np.testing.assert_allclose(np_yield(eff, ALPHA, k_c)[yielded], 0.0, atol=1e-8 * K_C)
    assert np.all(e_new[yielded] > np.asarray(eps_p)[yielded])
    np.testing.assert_allclose(new[~yielded], np.asarray(sig)[~yielded], rtol=1e-12, atol=1e-6)
    # the deviator of the matrix stress is scaled (direction kept); psi = 0 keeps I1
    ratio = np_deviator(new)[1] / np_deviator(sig)[1]
    np.testing.assert_allclose(ratio, ratio[:, :1] * np.ones((1, 4)), rtol=1e-7)
    if psi_deg == 0.0:
        np.testing.assert_allclose(np_invariants(new)[0], np_invariants(sig)[0], rtol=1e-12)


def test_cap_mode_caps_the_matrix_mean_at_the_apex():
    p = rock()
    sig = tile_rows(np.array([[60e6, 50e6, 3e6, 55e6], [-20e6, -5e6, 2e6, -10e6]]))
    dcbrt = tile_rows(np.array([0.0, 0.5]))
    new = np.asarray(update(model(tension="cap"), p, *still(sig, dcbrt=dcbrt))[0])
    assert np_invariants(new[0])[0] == pytest.approx(K_C / ALPHA, rel=1e-12)
    assert np.sqrt(np_invariants(new[0])[1]) == pytest.approx(0.0, abs=1e-3)
    paper = update(model(tension="paper"), p, *still(sig, dcbrt=dcbrt))[0]
    np.testing.assert_allclose(paper[0], sig[0], rtol=1e-14)  # tensile mean: left to GK


def test_fail_mode_first_mechanism_and_never_overwritten():
    p = rock()
    # shear: softening uniaxial compression marks 2 once eps_p >= eps_t / 2. Damage is on: the
    # post-peak snap must not create tensile damage (the local strain is the admissible one)
    out = uniaxial_plane_strain_point(model(), p, -1.0, 500, 2e-4)
    first = int(jnp.argmax(out["fail_mode"] > 0))
    assert int(out["fail_mode"][-1]) == 2
    assert float(out["eps_p"][first]) >= 1.5e-3 > float(out["eps_p"][first - 1])
    assert float(jnp.max(out["damage"])) < 1e-9
    dp_only = uniaxial_plane_strain_point(model(damage=False), p, -1.0, 500, 2e-4)
    np.testing.assert_allclose(out["axial_stress_pa"], dp_only["axial_stress_pa"], atol=1e-3)
    # never overwritten: a tensile-marked particle that now yields in shear stays 1;
    # tensile when D >= 0.5 (0.79^3 < 0.5 < 0.8^3)
    sig = tile_rows(np.array([[-80e6, -5e6, 10e6, -30e6]] * 3 + [[0.0] * 4] * 2))
    eps_p = tile_rows(np.array([2e-3, 2e-3, 0.0, 0.0, 0.0]))
    dcbrt = tile_rows(np.array([0.0, 0.0, 0.0, 0.79, 0.8]))
    fail = tile_rows(np.array([1, 0, 2, 0, 0], np.int32))
    f_new = update(model(), p, *still(sig, eps_p, dcbrt, fail))[4]
    assert f_new.dtype == jnp.int32
    np.testing.assert_array_equal(f_new[:5], [1, 2, 2, 0, 1])


def test_damage_diagnostic():
    d = jnp.asarray([0.0, 0.2, 0.9])
    np.testing.assert_allclose(damage_diagnostic(jnp.zeros(3), d), d)
    np.testing.assert_allclose(
        damage_diagnostic(jnp.asarray([0.0, 1e-3, 2e-3]), d), [0.0, 0.7, 1.0]
    )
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
        out = constitutive_update(
            m, q, s, jnp.zeros(4, dtype), dcbrt, jnp.zeros(4, jnp.int32), grad_v, 1e-5
        )
        return sum(jnp.sum(o) for o in out[:4]) / 1e6

    gp, gs = jax.jit(jax.grad(f, argnums=(0, 1)))(p, sig)
    assert gs.dtype == dtype
    assert all(bool(jnp.all(jnp.isfinite(x))) for x in [gs, *jax.tree_util.tree_leaves(gp)])


def test_smooth_update_converges_to_hard():
    """'paper' mode here; the 'cap' switches are covered by test_materials_dp (return_map)."""
    p = rock(dilatancy_angle_rad=math.radians(10.0))
    sig, eps_p, _, fail, grad_v = inputs(seed=7)
    dcbrt = jnp.linspace(0.0, 1.0, N)
    hard = update(model(), p, sig, eps_p, dcbrt, fail, grad_v, 1e-5)
    diffs = []
    for sharp in (10.0, 100.0, 1000.0):
        soft = update(model(sharpness=sharp), p, sig, eps_p, dcbrt, fail, grad_v, 1e-5)
        diffs.append(
            float(jnp.mean(jnp.abs(soft[1] - hard[1]))) / 15e6
            + float(jnp.mean(jnp.abs(soft[2] - hard[2]))) / 3e-3
        )
    assert diffs[0] > diffs[1] > diffs[2], diffs


def test_vmap_over_params_batch():
    sig, eps_p, dcbrt, fail, grad_v = inputs()
    cohesions = (10e6, 15e6, 20e6)
    batch = jax.vmap(lambda c: rock().replace(cohesion_pa=c))(jnp.asarray(cohesions))
    m = model()
    run = jax.jit(
        jax.vmap(lambda q: constitutive_update(m, q, sig, eps_p, dcbrt, fail, grad_v, 1e-5))
    )
    out = run(batch)
    for i, c in enumerate(cohesions):
        one = update(m, rock(cohesion_pa=c), sig, eps_p, dcbrt, fail, grad_v, 1e-5)
        np.testing.assert_allclose(out[1][i], one[1], rtol=1e-12, atol=1e-6)
