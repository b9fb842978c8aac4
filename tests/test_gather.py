"""`gather.take`: the neighbour gather primitive equals `a[idx]` in value, forward and reverse
derivatives and every batching layout (tangents of jacfwd, batched runs, batched indices)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.sph.gather import UNROLL_BATCH, materialise, take

N, K, F = 30, 6, 3
RNG = np.random.default_rng(7)
A = jnp.asarray(RNG.normal(size=(N, F)))
IDX = jnp.asarray(RNG.integers(0, N, (N, K)), jnp.int32)


@pytest.mark.parametrize("shape", [(N,), (N, F), (N, 2, 2)])
def test_value_matches_indexing(shape):
    a = jnp.asarray(RNG.normal(size=shape))
    np.testing.assert_array_equal(take(a, IDX), a[IDX])
    np.testing.assert_array_equal(jax.jit(take)(a, IDX), a[IDX])
    rows = jnp.asarray([3, 0, 29], jnp.int32)
    np.testing.assert_array_equal(take(a, rows), a[rows])


def test_integer_and_bool_tables():
    a = jnp.arange(N, dtype=jnp.int32) * 2
    np.testing.assert_array_equal(take(a, IDX), a[IDX])
    b = jnp.arange(N) % 3 == 0
    np.testing.assert_array_equal(take(b, IDX), b[IDX])


def _f(th, gather):
    x = A * th[0] + th[1] ** 2
    return jnp.sum(jnp.sin(gather(x, IDX)) * jnp.cos(x)[:, None, :], axis=1)


def test_forward_and_reverse_derivatives():
    th = jnp.asarray([1.3, 0.7])
    ref = lambda x, i: x[i]  # noqa: E731
    np.testing.assert_allclose(jax.jacfwd(_f)(th, take), jax.jacfwd(_f)(th, ref), rtol=1e-13)
    np.testing.assert_allclose(jax.jacrev(_f)(th, take), jax.jacrev(_f)(th, ref), rtol=1e-13)
    # and against central differences
    e = jnp.asarray([1e-6, 0.0])
    fd = (_f(th + e, take) - _f(th - e, take)) / 2e-6
    np.testing.assert_allclose(jax.jacfwd(_f)(th, take)[..., 0], fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("n_batch", [3, UNROLL_BATCH + 1])
def test_batching_layouts(n_batch):
    ab = jnp.asarray(RNG.normal(size=(n_batch, N, F)))
    ib = jnp.asarray(RNG.integers(0, N, (n_batch, N, K)), jnp.int32)
    np.testing.assert_array_equal(jax.vmap(take, (0, None))(ab, IDX), ab[:, IDX])
    np.testing.assert_array_equal(
        jax.vmap(take)(ab, ib), jnp.stack([ab[b][ib[b]] for b in range(n_batch)])
    )
    np.testing.assert_array_equal(jax.vmap(take, (None, 0))(A, ib), A[ib])
    np.testing.assert_array_equal(
        jax.vmap(take, (1, None))(jnp.moveaxis(ab, 0, 1), IDX), ab[:, IDX]
    )


def test_derivatives_of_batched_runs():
    ab = jnp.asarray(RNG.normal(size=(4, N, F)))

    def loss(th, gather):
        return jnp.sum(jax.vmap(lambda x: jnp.sin(gather(x * th, IDX)))(ab))

    ref = lambda x, i: x[i]  # noqa: E731
    assert jax.grad(loss)(1.2, take) == pytest.approx(float(jax.grad(loss)(1.2, ref)), rel=1e-13)
    assert jax.jacfwd(loss)(1.2, take) == pytest.approx(float(jax.jacfwd(loss)(1.2, ref)), 1e-13)
    assert jax.hessian(loss)(1.2, take) == pytest.approx(float(jax.hessian(loss)(1.2, ref)), 1e-12)


def test_bad_input():
    with pytest.raises(TypeError, match="idx must be an integer"):
        take(A, IDX.astype(jnp.float32))
    with pytest.raises(ValueError, match="leading particle axis"):
        take(jnp.float32(1.0), IDX)


def test_materialise_is_the_identity_in_value_and_derivatives():
    np.testing.assert_array_equal(jax.jit(materialise)(A), A)
    f = lambda th: jnp.sum(jnp.sin(materialise(A * th)) ** 2)  # noqa: E731
    g = lambda th: jnp.sum(jnp.sin(A * th) ** 2)  # noqa: E731
    assert jax.grad(f)(0.7) == pytest.approx(float(jax.grad(g)(0.7)), rel=1e-13)
    assert jax.jacfwd(f)(0.7) == pytest.approx(float(jax.jacfwd(g)(0.7)), rel=1e-13)
    np.testing.assert_array_equal(jax.vmap(materialise)(jnp.stack([A, 2 * A])), [A, 2 * A])


def test_materialise_keeps_integer_index_maps():
    # the ghost band's back map: an int array, written by the scatter itself (no tangent),
    # equal in value and dtype, also under vmap and inside a differentiated function
    back = jnp.array([3, 0, 2, 2, 1], jnp.int32)
    out = materialise(back)
    assert out.dtype == jnp.int32
    np.testing.assert_array_equal(np.asarray(out), np.asarray(back))
    batched = jax.vmap(materialise)(jnp.stack([back, back[::-1]]))
    np.testing.assert_array_equal(np.asarray(batched[1]), np.asarray(back[::-1]))
    vals = jnp.arange(4.0)

    def f(s):
        idx = materialise(jnp.argsort(vals * s).astype(jnp.int32))
        return jnp.sum(take(vals * s, idx) ** 2)

    np.testing.assert_allclose(float(jax.grad(f)(2.0)), 2 * 2.0 * float(jnp.sum(vals**2)))
