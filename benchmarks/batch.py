"""Batched Params: one vmapped `simulate` over B parameter sets against B single runs.

    python benchmarks/batch.py                 # B = 1, 2, 4, 8 at dx 2 mm (1,240 particles)
    python benchmarks/batch.py --quick         # B = 1, 8 at dx 2 mm, fewer steps (~2 min, 2 cores)
    python benchmarks/batch.py --dx-mm 1 --steps 400 --json
    python benchmarks/batch.py --diagnose      # also: vmap with the neighbour rebuild hoisted out

Compile excluded (each variant runs once before it is timed). The B parameter sets differ in
cohesion (the cohesion study's batch). `loop`: the same jitted `simulate` called B times;
`vmap`: `jax.vmap(simulate, in_axes=(None, 0, None, None))`, one call. speed-up = loop / vmap
wall time (> 1: the batch is faster).

Why vmap may not pay on a CPU: `simulate` rebuilds neighbours under `lax.cond`; with a batched
predicate `vmap` turns it into a `select`, so the cell-list rebuild (sort, 9-cell gather, top_k)
runs every step for every member instead of every ~100 steps. `--diagnose` measures a vmapped
step with the rebuild replaced by "keep the table" (monkeypatched `integrate._maybe_rebuild`;
timing only, never for results) to separate that cost from the cost of batched gathers.

Rows: variant, batch, n_particles, n_steps, wall_s, per_member_step_us, speedup_vs_loop, device.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np


def _setups(dx_mm: float, batch: int):
    from rocksph_jax import build, load_case

    return [build(load_case(None, [f"specimen.dx_mm={dx_mm}", f"material.cohesion_MPa={c}"]))
            for c in np.linspace(8.0, 20.0, batch)]


def _time(fn, repeats: int = 1) -> float:
    jax.block_until_ready(fn())  # compile + warm up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def measure(dx_mm: float, batch: int, n_steps: int, diagnose: bool, repeats: int) -> list[dict]:
    from rocksph_jax import initial_state, simulate
    from rocksph_jax.run.batch import stack_params
    from rocksph_jax.sph import integrate as integ
    from rocksph_jax.sph.compile_options import jit

    setups = _setups(dx_mm, batch)
    s = setups[0]
    st = initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    one = jit(simulate, static_argnums=(0, 3))
    many = jit(jax.vmap(simulate, in_axes=(None, 0, None, None)), static_argnums=(0, 3))
    P = stack_params([x.params for x in setups])

    def loop():
        return [one(s.model, x.params, st, n_steps) for x in setups]

    rows = []
    t_loop = _time(loop, repeats)
    t_vmap = _time(lambda: many(s.model, P, st, n_steps), repeats)
    variants = [("loop", t_loop), ("vmap", t_vmap)]
    if diagnose:
        orig = integ._maybe_rebuild
        integ._maybe_rebuild = lambda model, state, u: state.nbrs  # timing only
        try:
            nr = jit(jax.vmap(integ.simulate, in_axes=(None, 0, None, None)),
                         static_argnums=(0, 3))
            variants.append(("vmap_no_rebuild_select", _time(lambda: nr(s.model, P, st, n_steps),
                                                             repeats)))
        finally:
            integ._maybe_rebuild = orig
    for name, t in variants:
        rows.append({
            "variant": name, "batch": batch, "n_particles": s.particles.n, "n_steps": n_steps,
            "wall_s": round(t, 3),
            "per_member_step_us": round(1e6 * t / (batch * n_steps), 1),
            "speedup_vs_loop": round(t_loop / t, 3),
            "device": str(jax.devices()[0].device_kind),
        })
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--dx-mm", type=float, default=2.0)
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--batches", default=None, help="comma list, default 1,2,4,8")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--diagnose", action="store_true")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    steps = a.steps or (200 if a.quick else 500)
    steps = 20 * max(1, steps // 20)
    batches = [int(b) for b in (a.batches or ("1,8" if a.quick else "1,2,4,8")).split(",")]
    rows = []
    for b in batches:
        rows += measure(a.dx_mm, b, steps, a.diagnose, a.repeats)
        if not a.json:
            for r in rows[-(3 if a.diagnose else 2):]:
                print(f"{r['variant']:>24} B={r['batch']:<3} N={r['n_particles']:<6} "
                      f"steps={r['n_steps']:<5} wall {r['wall_s']:8.3f} s  "
                      f"{r['per_member_step_us']:9.1f} us/member-step  speed-up "
                      f"{r['speedup_vs_loop']:.2f}  [{r['device']}]", flush=True)
    if a.json:
        json.dump(rows, sys.stdout, indent=1)
        print()
    return 0


if __name__ == "__main__":
    jnp.zeros(())  # initialise the backend before timing
    sys.exit(main())
