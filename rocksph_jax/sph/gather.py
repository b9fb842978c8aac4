"""Neighbour gathers `a[idx]` laid out for the CPU, and kept so under `jacfwd` and `vmap`.

Profile (docs/performance.md): on XLA:CPU a gather of rows `a[idx]` with a (N, F) costs ~8x a
gather of each column, a (N,), because the row version lowers to a windowed gather. Worse, when
`a` carries a batch axis that `idx` does not (the P tangents of `jax.jacfwd`, the members of a
vmapped batch of runs), JAX's batching rule turns the batch into a strided window as well: the
curve Jacobian was 20-40x the forward run, mostly in those gathers.

`take(a, idx)` is one linear primitive with its own rules:

* lowering: one 1-D gather per column of `a`, stacked (XLA fuses the stack into the consumer),
  each from a materialised copy of the column (`_materialised`);
* batching: the batch axis is folded into the particle axis (`a` (B, N, F) -> (B N, F), `idx`
  offset by b N), so a batch of tangents or of runs is again one 1-D gather per column;
* JVP: `take(a_dot, idx)` (linear); transpose: scatter-add of the cotangent (reverse mode).

idx: integer array of any shape with entries in [0, N); a: (N, *F). Result idx.shape + F.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.extend.core import Primitive
from jax.interpreters import ad, batching, mlir

__all__ = ["take", "materialise"]

take_p = Primitive("rocksph_take")
# batches up to this size with shared indices are gathered member by member (no index copy)
UNROLL_BATCH = 16


def take(a: jax.Array, idx: jax.Array) -> jax.Array:
    """Rows of `a` (N, *F) at `idx` (integer, any shape): `a[idx]`, shape idx.shape + F."""
    a = jnp.asarray(a)
    idx = jnp.asarray(idx)
    if not jnp.issubdtype(idx.dtype, jnp.integer):
        raise TypeError(f"take: idx must be an integer array, got {idx.dtype}")
    if a.ndim == 0:
        raise ValueError("take: a must have a leading particle axis")
    return take_p.bind(a, idx)


def materialise(a: jax.Array) -> jax.Array:
    """a (N, ...) unchanged in value, in its own buffer: per-particle results that the pair
    passes broadcast over the K slots (the stress of particle i) are then computed once per
    particle, not once per slot (see `_materialised`). Differentiable and batchable as `take`.
    An integer a (an index map, no tangent) is written by the scatter itself: its producer then
    runs once, not inside every gather that reads the indices."""
    a = jnp.asarray(a)
    if jnp.issubdtype(a.dtype, jnp.integer):
        return jnp.stack(_per_column(a, _materialised), axis=-1).reshape(a.shape)
    return take(a, jnp.arange(a.shape[0], dtype=jnp.int32))


def _materialised(col: jax.Array) -> jax.Array:
    """col (N,) written to its own buffer by an identity scatter. XLA:CPU fuses an operand's
    producer (the weakened stress, the artificial stress, their tangents) into the gather that
    reads it and recomputes it for every one of the K slots: 30x the work of the producer.
    Neither `optimization_barrier` (expanded before fusion on CPU) nor a `cond` stops that; a
    scatter is a fusion root, so the producer runs once per particle (benchmarks in
    docs/performance.md)."""
    rows = jnp.arange(col.shape[0], dtype=jnp.int32)
    return jnp.zeros_like(col).at[rows].set(col, unique_indices=True, indices_are_sorted=True)


def _per_column(a: jax.Array, fn) -> list[jax.Array]:
    """fn applied to each column (N,) of a (N, ...) flattened to (N, F)."""
    flat = a.reshape(a.shape[0], -1)
    return [fn(flat[:, c]) for c in range(flat.shape[1])]


def _columns(a: jax.Array, idx: jax.Array) -> jax.Array:
    cols = _per_column(a, lambda col: jnp.take(_materialised(col), idx, mode="clip"))
    return jnp.stack(cols, axis=-1).reshape(idx.shape + a.shape[1:])


def _abstract_eval(a, idx):
    return a.update(shape=idx.shape + a.shape[1:])


def _jvp(primals, tangents):
    a, idx = primals
    a_dot, _ = tangents
    out = take_p.bind(a, idx)
    if type(a_dot) is ad.Zero:
        return out, ad.Zero(out.aval)
    return out, take_p.bind(ad.instantiate_zeros(a_dot), idx)


def _transpose(ct, a, idx):
    if not ad.is_undefined_primal(a) or ad.is_undefined_primal(idx):
        raise NotImplementedError("take is linear in its first argument only")
    shape = a.aval.shape
    if type(ct) is ad.Zero:
        return ad.Zero(a.aval), None
    flat_ct = ct.reshape(idx.size, -1)
    flat = jnp.zeros((shape[0], flat_ct.shape[1]), ct.dtype).at[idx.reshape(-1)].add(flat_ct)
    return flat.reshape(shape), None


def _batch(args, dims):
    a, idx = args
    da, di = dims
    if da is None:  # not mapped: only the indices batched, a plain gather of more indices
        return take_p.bind(a, idx), di
    a = jnp.moveaxis(a, da, 0)
    n_batch, n = a.shape[0], a.shape[1]
    if di is None:
        if n_batch <= UNROLL_BATCH:  # P tangents, a few runs: reuse idx, no index copies
            return jnp.stack([take_p.bind(a[b], idx) for b in range(n_batch)]), 0
        idx = jnp.broadcast_to(idx, (n_batch, *idx.shape))
    else:
        idx = jnp.moveaxis(idx, di, 0)
    offset = (jnp.arange(n_batch, dtype=idx.dtype) * n).reshape((n_batch,) + (1,) * (idx.ndim - 1))
    return take_p.bind(a.reshape((n_batch * n, *a.shape[2:])), idx + offset), 0


take_p.def_impl(_columns)
take_p.def_abstract_eval(_abstract_eval)
ad.primitive_jvps[take_p] = _jvp
ad.primitive_transposes[take_p] = _transpose
batching.primitive_batchers[take_p] = _batch
mlir.register_lowering(take_p, mlir.lower_fun(_columns, multiple_results=False))
