"""Why `rocksph_jax.sph.gather.take` exists: neighbour-gather layouts timed on this device.

    python benchmarks/gather_layout.py [--json]

N = 4,972 particles, K = 32 slots with the locality of the lattice (neighbours within +-150
rows), float32, B = 4 tangents; milliseconds per call (median of 30, compile excluded):

* rows:      `a[idx]` with a (N, 2)                     vs one 1-D gather per column (`take`);
* batched:   the same under `vmap` over B (the tangents of `jacfwd`);
* producer:  `heavy(x)[idx]` where `heavy` (20 transcendental ops) feeds the gather: XLA fuses it
  into the gather and recomputes it per slot; `optimization_barrier` does not stop that on CPU,
  `take` (identity scatter, then gather) does.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from rocksph_jax.sph.gather import take

N, K, B = 4972, 32, 4


def _ms(fn, *args, n: int = 30) -> float:
    fn = jax.jit(fn)
    jax.block_until_ready(fn(*args))
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(ts))


def _heavy(x):
    for _ in range(10):
        x = jnp.sin(x) * 1.1 + jnp.sqrt(jnp.abs(x) + 1.0)
    return x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    near = np.arange(N)[:, None] + rng.integers(-150, 150, (N, K))
    idx = jnp.asarray(np.clip(near, 0, N - 1), jnp.int32)
    a = jnp.asarray(rng.normal(size=(N, 2)), jnp.float32)
    ab = jnp.asarray(rng.normal(size=(B, N, 2)), jnp.float32)
    x = jnp.asarray(rng.normal(size=(N,)), jnp.float32)

    def rows(a):
        return jnp.sum(a[idx], axis=1)

    def cols(a):
        return jnp.sum(take(a, idx), axis=1)

    def fused(x):
        return jnp.sum(jnp.take(_heavy(x), idx, mode="clip"), axis=1)

    def barrier(x):
        return jnp.sum(jnp.take(jax.lax.optimization_barrier(_heavy(x)), idx, mode="clip"), 1)

    def taken(x):
        return jnp.sum(take(_heavy(x), idx), axis=1)

    table = [
        ("rows a[idx], a (N, 2)", _ms(rows, a)),
        ("take(a, idx): a column at a time", _ms(cols, a)),
        ("vmap over B: a[idx]", _ms(jax.vmap(rows), ab)),
        ("vmap over B: take", _ms(jax.vmap(cols), ab)),
        ("heavy(x) alone (N,)", _ms(_heavy, x)),
        ("heavy(x)[idx] (fused, per slot)", _ms(fused, x)),
        ("optimization_barrier(heavy(x))[idx]", _ms(barrier, x)),
        ("take(heavy(x), idx)", _ms(taken, x)),
    ]
    rows_out = [{"case": c, "ms": round(t, 4), "device": jax.devices()[0].device_kind}
                for c, t in table]
    if args.json:
        print(json.dumps(rows_out))
        return 0
    print(f"N {N}, K {K}, B {B}, float32, device {jax.devices()[0].device_kind}")
    for r in rows_out:
        print(f"  {r['case']:40s} {r['ms']:8.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
