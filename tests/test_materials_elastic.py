"""Plane-strain hypoelasticity on single material points: invariants, principal stresses,
Jaumann rate (objectivity), elastic constants. No SPH."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.sph.materials import (
    deviator,
    invariants,
    jaumann_rate,
    max_principal,
    plane_strain_modulus,
    poisson_ratio,
    principal_in_plane,
    sqrt_j2,
    youngs_modulus,
)
from tests._materials_helpers import random_stresses, rock, stress


def full_tensor(sig):
    """(n, 4) -> (n, 3, 3) numpy tensors."""
    sig = np.asarray(sig)
    t = np.zeros(sig.shape[:-1] + (3, 3))
    t[..., 0, 0], t[..., 1, 1], t[..., 2, 2] = sig[..., 0], sig[..., 1], sig[..., 3]
    t[..., 0, 1] = t[..., 1, 0] = sig[..., 2]
    return t


def test_invariants_of_uniaxial_stress_and_deviator_is_traceless():
    i1, j2 = invariants(stress(xx=3e6))
    assert float(i1) == pytest.approx(3e6)
    assert float(j2) == pytest.approx(3e12)  # s^2 / 3
    sig = random_stresses()
    mean, s = deviator(sig)
    np.testing.assert_allclose(s[:, 0] + s[:, 1] + s[:, 3], 0.0, atol=1e-6)
    t = full_tensor(sig)
    dev = t - np.trace(t, axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)
    np.testing.assert_allclose(invariants(sig)[1], 0.5 * np.sum(dev * dev, axis=(1, 2)), rtol=1e-12)
    np.testing.assert_allclose(3 * mean, np.trace(t, axis1=1, axis2=2), rtol=1e-12)


def test_principal_stresses_match_eigenvalues():
    sig = random_stresses(seed=1)
    s1, s2, theta = principal_in_plane(sig)
    eig = np.linalg.eigvalsh(full_tensor(sig)[:, :2, :2])
    np.testing.assert_allclose(s1, eig[:, 1], rtol=1e-10, atol=1e-3)
    np.testing.assert_allclose(s2, eig[:, 0], rtol=1e-10, atol=1e-3)
    # theta is the direction of s1: sigma n = s1 n
    n = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    sn = np.einsum("nab,nb->na", full_tensor(sig)[:, :2, :2], n)
    np.testing.assert_allclose(sn, np.asarray(s1)[:, None] * n, atol=1e-3)
    np.testing.assert_allclose(
        max_principal(sig), np.linalg.eigvalsh(full_tensor(sig))[:, 2], rtol=1e-10, atol=1e-3
    )


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_gradients_finite_at_equal_principal_values(dtype):
    def f(sig):
        s1, s2, theta = principal_in_plane(sig)
        return s1 + 2 * s2 + theta + max_principal(sig) + sqrt_j2(sig)

    sig = jnp.stack(
        [
            stress(dtype=dtype),
            stress(5e6, 5e6, 0.0, 5e6, dtype=dtype),
            stress(-2e6, -2e6, 0.0, 1e6, dtype=dtype),
        ]
    )
    g = jax.jit(jax.vmap(jax.grad(f)))(sig)
    assert g.dtype == dtype and bool(jnp.all(jnp.isfinite(g)))
    assert bool(jnp.all(jnp.isfinite(jax.jit(jax.vmap(jax.jacfwd(f)))(sig))))


def test_jaumann_rigid_rotation_of_uniaxial_stress():
    w, s = 3.0, 7e6
    grad_v = jnp.asarray([[0.0, -w], [w, 0.0]])  # v = (-w y, w x)
    rate = jaumann_rate(stress(xx=s), grad_v, 3.31e9, 2.5e9)
    np.testing.assert_allclose(rate, [0.0, 0.0, s * w, 0.0], atol=1e-6)


def test_jaumann_rate_is_objective_under_finite_rotation():
    """Integrating the rate along a rigid rotation rotates the tensor: R sigma R^T (RK4)."""
    w, angle, n = 2.0, np.pi / 3, 400
    dt = angle / w / n
    grad_v = jnp.asarray([[0.0, -w], [w, 0.0]])
    sig0 = stress(5e6, -2e6, 1.5e6, 0.7e6)

    def f(sig):
        return jaumann_rate(sig, grad_v, 3.31e9, 2.5e9)

    def rk4(sig, _):
        k1 = f(sig)
        k2 = f(sig + 0.5 * dt * k1)
        k3 = f(sig + 0.5 * dt * k2)
        k4 = f(sig + dt * k3)
        return sig + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

    sig, _ = jax.lax.scan(rk4, sig0, None, length=n)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    expect = rot @ full_tensor(sig0) @ rot.T
    got = full_tensor(sig)
    np.testing.assert_allclose(got, expect, atol=1e-6 * 5e6)
    np.testing.assert_allclose(invariants(sig), invariants(sig0), rtol=1e-9)


def test_jaumann_plane_strain_elastic_part():
    K, G = 3.31e9, 2.5e9
    grad_v = jnp.asarray([[1.0, 0.4], [0.4, -0.5]])  # symmetric: no spin
    rate = jaumann_rate(stress(), grad_v, K, G)
    tr, lam = 0.5, K - 2 * G / 3
    np.testing.assert_allclose(
        rate, [2 * G + lam * tr, -G + lam * tr, 0.8 * G, lam * tr], rtol=1e-12
    )


def test_elastic_constants_of_table1_rock():
    p = rock()
    K, G = p.bulk_modulus_pa, p.shear_modulus_pa
    E, nu, Ep = youngs_modulus(K, G), poisson_ratio(K, G), plane_strain_modulus(K, G)
    assert float(E) == pytest.approx(5.99e9, rel=1e-3)
    assert float(nu) == pytest.approx(0.198, abs=1e-3)
    assert float(Ep) == pytest.approx(6.24e9, rel=1e-3)
    assert float(Ep) == pytest.approx(float(E / (1 - nu**2)), rel=1e-12)
    assert float(E) == pytest.approx(float(p.youngs_modulus_pa), rel=1e-12)


def test_vmap_and_float32():
    sig = random_stresses(8, dtype=jnp.float32)
    grad_v = jnp.tile(jnp.asarray([[0.1, -2.0], [1.0, 0.3]], jnp.float32), (8, 1, 1))
    batched = jax.vmap(jaumann_rate, in_axes=(0, 0, None, None))(sig, grad_v, 3.31e9, 2.5e9)
    direct = jaumann_rate(sig, grad_v, 3.31e9, 2.5e9)
    assert batched.dtype == jnp.float32
    np.testing.assert_allclose(batched, direct, rtol=1e-6)
