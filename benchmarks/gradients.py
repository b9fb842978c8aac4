"""Time and peak memory of a forward run, its jacfwd and its checkpointed reverse-mode gradient.

    python benchmarks/gradients.py [--quick] [--json] [--dtype float64]

Scene: a 20 x 40 mm specimen with one 10 x 2.5 mm flaw at 45 deg, platen 2 m/s, smooth model
(sharpness 30); the particle count is set by dx (2.5 / 1.25 / 0.625 mm: ~120 / ~500 / ~2,000
particles). Differentiated parameters: cohesion, softening threshold, log10 k, m (P = 4).

* forward: the station curve (stress at every record) of one run;
* jacfwd:  `jax.jacfwd` of it w.r.t. the 4 parameters (P tangents carried with the state);
* reverse: `jax.value_and_grad` of a scalar loss of the curve with `simulate(checkpoint=True)`
  (nested `jax.checkpoint` scans: one state stored per record, each record's steps recomputed).

Time: wall seconds of the second call (the first compiles). Peak memory: XLA's compiled memory
analysis (temp + argument + output bytes, MB), robust on CPU and GPU. `--quick` (one small scene,
40 steps: three compilations dominate) finishes in 1-2 minutes on 2 CPU cores; the default
grid (3 particle counts, up to 800 steps) takes tens of minutes on a CPU.
`--json` prints one JSON list of rows (keys n_particles, n_steps, forward_s, jacfwd_s,
reverse_s, forward_peak_mb, jacfwd_peak_mb, reverse_peak_mb) instead of the table.

    python benchmarks/gradients.py --default [--dx-mm 1] [--json]

the jacfwd / forward ratio of the default case (50 x 100 mm, 45 deg flaw, hard switches; dx
1 mm: 4,972 particles) as in docs/performance.md: 100 steps from a state loaded by 200 steps,
`jax.jacfwd` of the record curve w.r.t. the same 4 parameters, best of `--repeats` (default 5)
alternating rounds of one forward and one jacfwd call (compile excluded); rows dx_mm,
n_particles, n_steps, forward_ms_per_step, jacfwd_ms_per_step, ratio (of the two bests) and
ratio_median (the median over the rounds of each round's jacfwd / forward: both from one phase
of a shared machine).
Compiled with the solver's XLA options (`rocksph_jax.sph.compile_options`: sums may be reordered);
`--strict-math` compiles in strict IEEE order instead (the table before those options).
`--set KEY=VALUE` (repeatable) adds a case override to that case (for instance
`--set numerics.skin_over_dx=0.3 --set numerics.neighbour_capacity=32`, the table before the
thinner skin).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

KEYS = ("n_particles", "n_steps", "forward_s", "jacfwd_s", "reverse_s", "forward_peak_mb",
        "jacfwd_peak_mb", "reverse_peak_mb")
FIELDS = ("cohesion_pa", "softening_threshold", "weibull_log10_k", "weibull_m")
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "single_flaw_45deg.toml"


def _setup(dx_mm: float, dtype: str):
    from rocksph_jax.case import config

    sets = ["specimen.width_mm=20", "specimen.height_mm=40", f"specimen.dx_mm={dx_mm}",
            "flaws.0.length_mm=10", "flaws.0.width_mm=2.5", "flaws.0.centre_mm=[10.0,20.0]",
            "loading.platen_speed_m_s=2.0", f'numerics.dtype="{dtype}"',
            "numerics.record_every=10", "model.sharpness=30"]
    return config.build(config.load_case(EXAMPLE, sets))


def _peak_mb(compiled) -> float:
    m = compiled.memory_analysis()
    if m is None:
        return float("nan")
    total = m.temp_size_in_bytes + m.argument_size_in_bytes + m.output_size_in_bytes
    return total / 2**20


def _time(fn, *args) -> tuple[float, float]:
    """(first call incl. compile, second call) wall seconds."""
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    t1 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return t1 - t0, time.perf_counter() - t1


def _jit(strict: bool):
    """The project's `jit` (reordered sums), or plain `jax.jit` (strict IEEE order)."""
    import jax

    from rocksph_jax.sph import compile_options

    return jax.jit if strict else compile_options.jit


def measure(dx_mm: float, n_steps: int, dtype: str = "float32",
            strict: bool = False) -> dict[str, float]:
    """One row of the table for a scene of spacing dx_mm run for n_steps steps."""
    import jax
    import jax.numpy as jnp

    from rocksph_jax.sph import integrate

    jit = _jit(strict)
    s = _setup(dx_mm, dtype)
    model, params = s.model, s.params
    st = integrate.initial_state(model, params, s.particles.X0, s.particles.edge_weight)
    theta = jnp.stack([getattr(params, f) for f in FIELDS])

    def curve(th, state, checkpoint=False):
        p = params.replace(**{f: th[i] for i, f in enumerate(FIELDS)})
        _, rec = integrate.simulate(model, p, state, n_steps, checkpoint=checkpoint)
        return rec.top_force_n_m / model.width_m

    def loss(th, state):
        y = curve(th, state, checkpoint=True) / 1e7
        return jnp.sum(y * y)

    fns = {"forward": jit(curve), "jacfwd": jit(jax.jacfwd(curve)),
           "reverse": jit(jax.value_and_grad(loss))}
    row: dict[str, float] = {"n_particles": int(s.particles.n), "n_steps": int(n_steps)}
    for name, fn in fns.items():
        compiled = fn.lower(theta, st).compile()
        row[f"{name}_peak_mb"] = round(_peak_mb(compiled), 3)
        _, again = _time(compiled, theta, st)
        row[f"{name}_s"] = round(again, 4)
    return {k: row[k] for k in KEYS}


DEFAULT_REPEATS = 5  # alternating forward / jacfwd rounds of --default


def default_ratio(dx_mm: float = 1.0, n_steps: int = 100, repeats: int = DEFAULT_REPEATS,
                  sets: tuple[str, ...] = (), strict: bool = False) -> dict:
    """jacfwd / forward wall time of the default case's record curve (see the docstring)."""
    import jax
    import jax.numpy as jnp

    from rocksph_jax.case import config
    from rocksph_jax.sph import compile_options, integrate

    jit = _jit(strict)

    s = config.build(config.load_case(None, [f"specimen.dx_mm={dx_mm}",
                                             "numerics.record_every=20", *sets]))
    model, params = s.model, s.params
    st = integrate.initial_state(model, params, s.particles.X0, s.particles.edge_weight)
    load = jit(integrate.simulate, static_argnums=(0, 3))
    st, _ = jax.block_until_ready(load(model, params, st, 200))
    theta = jnp.stack([getattr(params, f) for f in FIELDS])

    def curve(th, state):
        p = params.replace(**{f: th[i] for i, f in enumerate(FIELDS)})
        return integrate.simulate(model, p, state, n_steps)[1].top_force_n_m / model.width_m

    row: dict = {"dx_mm": dx_mm, "n_particles": int(s.particles.n), "n_steps": n_steps,
                 "neighbour_capacity": model.neighbour_capacity,
                 "xla_math": "strict" if strict else compile_options.describe()}
    fns = {"forward": jit(curve), "jacfwd": jit(jax.jacfwd(curve))}
    for fn in fns.values():
        jax.block_until_ready(fn(theta, st))  # compile
    # alternating rounds: a forward and a jacfwd call each, so that both see the same phase of
    # a shared machine (one compiled program drifts by up to 1.75 x, docs/performance.md)
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(theta, st))
            times[name].append(time.perf_counter() - t0)
    for name, ts in times.items():
        row[f"{name}_ms_per_step"] = round(1e3 * min(ts) / n_steps, 3)
    row["ratio"] = round(row["jacfwd_ms_per_step"] / row["forward_ms_per_step"], 2)
    row["ratio_median"] = round(statistics.median(
        j / f for f, j in zip(times["forward"], times["jacfwd"], strict=True)), 2)
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="one small scene, one short run")
    p.add_argument("--json", action="store_true", help="print one JSON list of rows")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.add_argument("--default", action="store_true",
                   help="the jacfwd / forward ratio of the default case (dx 1 mm: 4,972 particles)")
    p.add_argument("--dx-mm", type=float, default=1.0, help="spacing of the --default case")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="case override of the --default case (repeatable)")
    p.add_argument("--repeats", type=int, default=None,
                   help="alternating forward / jacfwd rounds of the --default case (>= 1; "
                   f"default {DEFAULT_REPEATS})")
    p.add_argument("--strict-math", action="store_true",
                   help="compile in strict IEEE order (plain jax.jit: the solver's XLA options "
                   "off), for a before / after pair")
    args = p.parse_args(argv)
    if args.set and not args.default:
        p.error("--set: allowed with --default only")
    if args.repeats is not None and not args.default:
        p.error("--repeats: allowed with --default only")
    if args.repeats is not None and args.repeats < 1:
        p.error(f"--repeats {args.repeats}: allowed >= 1")
    if args.default:
        import jax

        row = default_ratio(args.dx_mm, repeats=args.repeats or DEFAULT_REPEATS,
                            sets=tuple(args.set), strict=args.strict_math)
        if args.json:
            print(json.dumps([row]))
        else:
            print(f"device: {jax.devices()[0].platform}, float32, P = {len(FIELDS)}")
            print("  ".join(f"{k} {v}" for k, v in row.items()))
        return 0
    if args.dtype == "float64":
        os.environ.setdefault("JAX_ENABLE_X64", "1")
    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    grid = ([(2.5, 40)] if args.quick else
            [(2.5, 200), (2.5, 400), (2.5, 800), (1.25, 200), (1.25, 400), (0.625, 200)])
    rows = []
    for dx, n in grid:
        rows.append(measure(dx, n, args.dtype, args.strict_math))
        if not args.json:
            print(f"  measured dx {dx} mm, {n} steps", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"device: {jax.devices()[0].platform}, dtype {args.dtype}, P = {len(FIELDS)}")
    head = ("particles", "steps", "fwd s", "jacfwd s", "rev s", "fwd MB", "jacfwd MB", "rev MB")
    print(("{:>10}" * len(head)).format(*head))
    for r in rows:
        print(("{:>10}" * len(KEYS)).format(*[r[k] for k in KEYS]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
