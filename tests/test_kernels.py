"""Cubic spline kernel: normalisation, derivative, and SPH gradient consistency."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.sph import kernels


@pytest.mark.parametrize("h", [1e-3, 1.3e-3])
def test_kernel_integrates_to_one(h):
    # integral over the plane = int_0^{2h} W(r) 2 pi r dr, by fine trapezoid quadrature
    r = np.linspace(0.0, 2.0 * h, 200001)
    w = np.asarray(kernels.w(jnp.asarray(r, jnp.float64), h))
    integral = np.trapezoid(w * 2.0 * math.pi * r, r)
    assert abs(integral - 1.0) < 1e-3


def test_lattice_sum_is_one():
    dx, h = 1.0e-3, 1.3e-3
    i = np.arange(-5, 6)
    X, Y = np.meshgrid(i * dx, i * dx)
    r = np.hypot(X, Y)
    s = float(jnp.sum(kernels.w(jnp.asarray(r, jnp.float64), h))) * dx * dx
    assert abs(s - 1.0) < 1e-2


def test_derivative_matches_autodiff_and_support():
    h = 1.2e-3
    r = jnp.linspace(1e-6, 2.5 * h, 301, dtype=jnp.float64)
    auto = jax.vmap(jax.grad(lambda x: kernels.w(x, h)))(r)
    scale = 1.0 / h**3  # 2D: W ~ 1 / h^2, so dW/dr ~ 1 / h^3 (auto.max() is ~0: dW/dr <= 0)
    np.testing.assert_allclose(kernels.dw_dr(r, h), auto, rtol=1e-9, atol=1e-12 * scale)
    assert float(jnp.max(jnp.abs(kernels.w(r[r >= 2 * h], h)))) == 0.0


def _lattice_pairs(n=13, dx=1.0e-3, h_over_dx=1.3):
    from rocksph_jax.sph import integrate, physics
    from rocksph_jax.sph.state import Model

    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    X0 = jnp.asarray(np.stack([(i.ravel() + 0.5) * dx, (j.ravel() + 0.5) * dx], -1))
    model = Model(width_m=n * dx, height_m=n * dx, dx_m=dx, h_over_dx=h_over_dx, dtype="float64")
    u = jnp.zeros_like(X0)
    nbrs = integrate.rebuild_neighbours(model, X0, u)
    return X0, physics.pair_geometry(model, X0, u, nbrs)


@pytest.mark.parametrize("corrected", [False, True])
def test_gradient_of_linear_field(corrected):
    """Plain SPH is within 2 % in the interior (lattice sum error); the corrected gradient
    (default in the solver) is exact to round-off everywhere, free surfaces included."""
    from rocksph_jax.sph import physics

    X0, pairs = _lattice_pairs()
    A = jnp.array([[2.0, -3.0], [0.5, 1.5]])  # v = A x + c
    v = X0 @ A.T + jnp.array([0.1, -0.2])
    mass = jnp.full((X0.shape[0],), 2410.0 * 1e-6)
    rho = jnp.full((X0.shape[0],), 2410.0)
    g = np.asarray(physics.velocity_gradient(pairs, v, mass, rho, corrected))
    centre = int(np.argmin(np.sum((np.asarray(X0) - 6.5e-3) ** 2, axis=1)))
    if corrected:
        np.testing.assert_allclose(g, np.broadcast_to(A, g.shape), rtol=1e-9, atol=1e-9)
    else:
        np.testing.assert_allclose(g[centre], A, rtol=2e-2)
        corner = int(np.argmin(np.sum(np.asarray(X0) ** 2, axis=1)))
        assert np.max(np.abs(g[corner] - A)) > 0.2  # kernel deficiency at a free corner


def test_pair_terms_out_slots_are_exact_zeros_with_finite_derivatives():
    """pair_terms: the kernel's value and gradient on pairs, exactly 0 on slots that are out
    (padded r2 = 0, masked, gated off), and no NaN in forward or reverse mode through them."""
    h = 1.3e-3
    ang = jnp.asarray([0.3, 1.1, 2.0, 4.0, 5.5], jnp.float64)
    dist = jnp.asarray([0.0, 0.5 * h, 1.5 * h, 1.9 * h, 0.7 * h], jnp.float64)
    ok = jnp.asarray([False, True, True, True, False])
    sel = np.asarray(ok)

    def terms(d):
        rx, ry = d * jnp.cos(ang), d * jnp.sin(ang)
        return kernels.pair_terms(rx * rx + ry * ry, ok, h, rx, ry)

    r, w, gx, gy = (np.asarray(a) for a in terms(dist))
    d = np.asarray(dist)[sel]
    np.testing.assert_allclose(r[sel], d, rtol=1e-15)
    np.testing.assert_allclose(w[sel], np.asarray(kernels.w(jnp.asarray(d), h)), rtol=1e-14)
    dw = np.asarray(kernels.dw_dr(jnp.asarray(d), h))
    np.testing.assert_allclose(gx[sel], dw * np.cos(np.asarray(ang)[sel]), rtol=1e-13)
    np.testing.assert_allclose(gy[sel], dw * np.sin(np.asarray(ang)[sel]), rtol=1e-13)
    for a in (w, gx, gy):
        assert np.all(a[~sel] == 0.0)
    assert np.all(r[~sel] > 2.0 * h)  # outside the support

    def loss(x):
        _, w_, gx_, gy_ = terms(x)
        return jnp.sum(w_ * h**2) + jnp.sum((gx_ + 2.0 * gy_) * h**3)

    g = np.asarray(jax.grad(loss)(dist))
    t = np.asarray(jax.jvp(loss, (dist,), (jnp.ones_like(dist),))[1])
    assert np.all(np.isfinite(g)) and np.isfinite(t)
    assert np.all(g[~sel] == 0.0)  # no cotangent reaches an out slot
    # the pair slots' derivative against central differences (float64, step 1e-6 of r)
    for i in np.flatnonzero(sel):
        e = np.zeros(5)
        e[i] = 1e-6 * float(dist[i])
        fd = (float(loss(dist + e)) - float(loss(dist - e))) / (2 * e[i])
        assert abs(g[i] - fd) <= 1e-6 * abs(fd) + 1e-9 / h
