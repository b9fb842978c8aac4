"""Several pair sums over the neighbour slots in one pass: `pair_sums(*planes)`.

A pair pass ends in row sums over the K slots of several per-pair terms (the four components
of the velocity gradient, the four of the correction matrix, continuity; the two of the
momentum and the two of XSPH). Written as separate `jnp.sum`s, XLA:CPU emits one reduction
kernel per sum, and each re-gathers and recomputes the planes it reads (docs/performance.md:
the velocity-gradient region was 30 % of the step with nine of them). `pair_sums` is one
linear primitive lowered to a single variadic reduction: one loop over the (M, K) slots that
evaluates the fused producers of all the terms once per slot and keeps one accumulator each.

* planes: F arrays of one shape (..., K) and dtype; result: F arrays (...,), the sums over
  the last axis (sum_k plane[..., k]), in the order given.
* JVP: `pair_sums` of the tangent planes (linear; so the tangents of `jacfwd`, batched, are
  again one multi-output pass); transpose: each cotangent broadcast over the K slots (reverse
  mode); batching: the batch axis moved in front, batched and unbatched planes summed in one
  pass each.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax
from jax.extend.core import Primitive
from jax.interpreters import ad, batching, mlir

__all__ = ["pair_sums"]

pair_sums_p = Primitive("rocksph_pair_sums")
pair_sums_p.multiple_results = True


def pair_sums(*planes: jax.Array) -> list[jax.Array]:
    """Row sums over the last axis of each plane (..., K), all in one reduction pass."""
    planes = [jnp.asarray(p) for p in planes]
    if not planes:
        return []
    shape, dtype = planes[0].shape, planes[0].dtype
    for p in planes:
        if p.shape != shape or p.dtype != dtype:
            raise ValueError(
                f"pair_sums: planes must share shape and dtype, got {p.shape} {p.dtype} "
                f"and {shape} {dtype}"
            )
    if not shape:
        raise ValueError("pair_sums: planes need a slot axis (..., K)")
    return pair_sums_p.bind(*planes)


def _variadic(*planes):
    zeros = tuple(jnp.zeros((), p.dtype) for p in planes)
    out = lax.reduce(tuple(planes), zeros,
                     lambda a, b: tuple(x + y for x, y in zip(a, b, strict=True)),
                     (planes[0].ndim - 1,))
    return list(out)


def _abstract_eval(*planes):
    return [p.update(shape=p.shape[:-1]) for p in planes]


def _jvp(primals, tangents):
    out = pair_sums_p.bind(*primals)
    live = [i for i, t in enumerate(tangents) if type(t) is not ad.Zero]
    out_t = [ad.Zero(o.aval) for o in out]
    if live:  # output c depends on plane c only: the zero tangents stay symbolic
        sums = pair_sums_p.bind(*[tangents[i] for i in live])
        for i, s in zip(live, sums, strict=True):
            out_t[i] = s
    return out, out_t


def _transpose(cts, *planes):
    res = []
    for ct, p in zip(cts, planes, strict=True):
        if not ad.is_undefined_primal(p):
            res.append(None)
        elif type(ct) is ad.Zero:
            res.append(ad.Zero(p.aval))
        else:
            res.append(jnp.broadcast_to(ct[..., None], p.aval.shape))
    return res


def _batch(args, dims):
    out, out_dims = [None] * len(args), [None] * len(args)
    for mapped in (False, True):
        group = [i for i, d in enumerate(dims) if (d is not batching.not_mapped) == mapped]
        if not group:
            continue
        # the batch axis in front (one size per vmap), the slot axis stays last
        planes = [jnp.moveaxis(args[i], dims[i], 0) if mapped else args[i] for i in group]
        for i, s in zip(group, pair_sums_p.bind(*planes), strict=True):
            out[i], out_dims[i] = s, 0 if mapped else batching.not_mapped
    return out, out_dims


pair_sums_p.def_impl(_variadic)
pair_sums_p.def_abstract_eval(_abstract_eval)
ad.primitive_jvps[pair_sums_p] = _jvp
ad.primitive_transposes[pair_sums_p] = _transpose
batching.primitive_batchers[pair_sums_p] = _batch
mlir.register_lowering(pair_sums_p, mlir.lower_fun(_variadic, multiple_results=True))
