"""Particle-steps per second of `simulate` (compile excluded) by model, size and dtype.

    python benchmarks/throughput.py            # table: elastic and full mixed model, ~1k/5k/20k
    python benchmarks/throughput.py --quick    # ~1k and 5k only, fewer steps (< 2 min, 2 cores)
    python benchmarks/throughput.py --json     # one JSON list of rows instead of the table

Rows: model, n_particles, dtype, n_steps, wall_s, particle_steps_per_s, compile_s, device.
Models: "elastic" (plasticity, damage, friction off; intact specimen) and "mixed" (the default
case: DP + GK + friction + artificial stress + XSPH, 45 deg flaw). Specimen 50 x 100 mm,
dx 2 / 1 / 0.5 mm.

    python benchmarks/throughput.py --pieces [--quick]   # the cost of each physics piece

    python benchmarks/throughput.py --dx-mm 1,0.5,0.25,0.125 --steps 200   # chosen sizes

    python benchmarks/throughput.py --quick --repeats 3 \
        --versus "numerics.skin_over_dx=0.3 numerics.neighbour_capacity=32"   # A/B, one run

`--versus-strict` runs every row also compiled in strict IEEE order (row label `strict`; the
solver's own functions reorder sums: `rocksph_jax.sph.compile_options`).

`--set KEY=VALUE` (repeatable) applies a case override to every row; `--versus "K=V ..."` runs
every row a second time with those overrides as well (row label `versus`), so that a before /
after table comes from one run on one machine; `--repeats N` times N rounds, each row and
variant once per round in turn (all compiled and loaded first), and keeps each one's best; with
N > 1 the table adds the median rate and the spread (slowest / fastest round: on a shared
machine one compiled program drifts by up to 1.75 x within a process, docs/performance.md
Speed X), and the JSON the wall of every round (`wall_s_rounds`).

(dx 1 / 0.5 / 0.25 / 0.125 mm: ~5k / 20k / 80k / 320k particles; the accelerator check). `--pieces`
runs the 45 deg case with the pieces added one at a time: "elastic45" (all failure physics,
friction, artificial stress and XSPH off), then +DP, +GK, +friction, +AS, +XSPH (= the full
default model), then "weibull" (the full model with the per-particle Weibull flaws,
material.heterogeneity = "weibull", in place of the continuum GK), and adds `cost_vs_elastic`
to each row. As in every table here, all rows are compiled and loaded first and every round
(`--repeats`) times each of them in turn: a phase of the machine then slows every piece alike.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import jax

MODELS = {
    "elastic": ["model.plasticity=false", "model.damage=false", "model.friction=false", "flaws=[]"],
    "mixed": [],
}
# "Model only what a scene requires": the 45 deg case with physics pieces added one at a time
# (each row's compiled step holds only the pieces switched on; tests/test_model_pruning.py).
_OFF = ["model.plasticity=false", "model.damage=false", "model.friction=false",
        "model.artificial_stress=false", "model.xsph=false"]
PIECES = {
    "elastic45": _OFF,
    "+DP": _OFF[1:],
    "+GK": _OFF[2:],
    "+friction": _OFF[3:],
    "+AS": _OFF[4:],
    "+XSPH": [],
    "weibull": ['material.heterogeneity="weibull"'],  # the full model, GK -> per-particle flaws
}


def _prepare(model_name: str, dx_mm: float, dtype: str, n_steps: int,
             extra: tuple[str, ...], strict: bool) -> dict:
    """One row's setup, compiled function and loaded state (the compile and load timed)."""
    from rocksph_jax import build, initial_state, load_case, simulate
    from rocksph_jax.sph import compile_options

    sets = [
        f"specimen.dx_mm={dx_mm}",
        f'numerics.dtype="{dtype}"',
        "numerics.record_every=20",
        *{**MODELS, **PIECES}[model_name],
        *extra,
    ]
    s = build(load_case(None, sets))
    st = initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight, seed=s.seed)
    # advance into the loaded regime so the timing sees a stressed, cracking specimen
    options = None if strict else compile_options.compiler_options()
    sim = jax.jit(simulate, static_argnums=(0, 3), compiler_options=options)
    t0 = time.perf_counter()
    st, _ = jax.block_until_ready(sim(s.model, s.params, st, n_steps))
    return {"setup": s, "sim": sim, "state": st, "first_s": time.perf_counter() - t0,
            "xla_math": "strict" if options is None else "reassociate", "walls": []}


def measure(specs: list[tuple[str, float, str, int]],
            variants: list[tuple[str, tuple[str, ...], bool]], repeats: int = 1) -> list[dict]:
    """One row per spec (model, dx mm, dtype, steps) and variant (label, case overrides, strict
    math): every row compiled and loaded first, then `repeats` rounds that time each row in
    turn (best kept), so that a slow phase of a shared machine hits all of them alike (the
    table's rows are compared with each other: they must share the phases too)."""
    jobs = [(spec, variant) for spec in specs for variant in variants]
    prepared = [_prepare(m, dx, dt, n, extra, strict)
                for (m, dx, dt, n), (_, extra, strict) in jobs]
    for _ in range(max(1, repeats)):
        for ((_, _, _, n_steps), _), r in zip(jobs, prepared, strict=True):
            s = r["setup"]
            t0 = time.perf_counter()
            r["out"] = jax.block_until_ready(r["sim"](s.model, s.params, r["state"], n_steps))
            r["walls"].append(time.perf_counter() - t0)
    return [_row(spec, variant, r) for (spec, variant), r in zip(jobs, prepared, strict=True)]


def _row(spec: tuple[str, float, str, int], variant: tuple[str, tuple[str, ...], bool],
         r: dict) -> dict:
    (model_name, _, dtype, n_steps), (label, extra, _) = spec, variant
    s, walls, n = r["setup"], sorted(r["walls"]), r["setup"].particles.n
    wall = walls[0]
    return {
        "model": model_name,
        "variant": label,
        "sets": list(extra),
        "xla_math": r["xla_math"],
        "n_particles": n,
        "dtype": dtype,
        "n_steps": n_steps,
        "wall_s": round(wall, 4),
        "particle_steps_per_s": n * n_steps / wall,
        "median_particle_steps_per_s": n * n_steps / statistics.median(walls),
        "spread": walls[-1] / wall,  # slowest round / fastest
        "wall_s_rounds": [round(w, 4) for w in r["walls"]],
        "compile_s": round(r["first_s"] - wall, 2),  # the first call less one timed call
        "neighbour_capacity": s.model.neighbour_capacity,
        "overflow": bool(r["out"][0].nbrs.overflow),
        "device": str(jax.devices()[0].device_kind),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="~1k and 5k particles, fewer steps")
    ap.add_argument("--json", action="store_true", help="print one JSON list of rows")
    ap.add_argument(
        "--dtype",
        action="append",
        choices=("float32", "float64"),
        help="dtypes to run (default float32)",
    )
    ap.add_argument("--models", default="elastic,mixed")
    ap.add_argument("--dx-mm", default=None, help="comma list of spacings (mm), e.g. 1,0.5")
    ap.add_argument("--steps", type=int, default=200, help="steps per size with --dx-mm")
    ap.add_argument(
        "--pieces",
        action="store_true",
        help="cost of each physics piece: the 45 deg case, elastic then +DP +GK +friction "
        "+AS +XSPH (cumulative), at dx 1 mm (N ~5,000)",
    )
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="case override for every row (repeatable)")
    ap.add_argument("--versus", default=None, metavar='"KEY=VALUE ..."',
                    help="run every row also with these overrides (after --set), alternating")
    ap.add_argument("--versus-strict", action="store_true",
                    help="run every row also compiled in strict IEEE order (the solver's XLA "
                    "options off: rocksph_jax.sph.compile_options); label `strict`")
    ap.add_argument("--repeats", type=int, default=1,
                    help="timed rounds (each variant of a row once per round), best kept")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats {args.repeats}: allowed >= 1")
    variants = [("", tuple(args.set), False)]
    if args.versus is not None:
        if not args.versus.split():
            ap.error("--versus: give at least one KEY=VALUE")
        variants.append(("versus", (*args.set, *args.versus.split()), False))
    if args.versus_strict:
        variants.append(("strict", tuple(args.set), True))
    dtypes = args.dtype or ["float32"]
    if "float64" in dtypes:
        jax.config.update("jax_enable_x64", True)
    sizes = [(2.0, 400), (1.0, 200)] if args.quick else [(2.0, 1000), (1.0, 500), (0.5, 200)]
    if args.dx_mm:
        steps = 20 * max(1, args.steps // 20)
        sizes = [(float(d), steps) for d in args.dx_mm.split(",")]
    models = args.models.split(",")
    if args.pieces:
        models, sizes = list(PIECES), [(1.0, 200 if args.quick else 1000)]
    # the rows are compared with each other (pieces, mixed / elastic, versus): all in every round
    rows = measure([(m, dx, dt, n) for m in models for dt in dtypes for dx, n in sizes],
                   variants, args.repeats)
    if args.pieces:  # step cost of each cumulative model relative to the elastic one
        base = {label: next(r for r in rows if r["variant"] == label) for label, *_ in variants}
        for r in rows:
            r["cost_vs_elastic"] = (base[r["variant"]]["particle_steps_per_s"]
                                    / r["particle_steps_per_s"])
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"device: {rows[0]['device']}, jax {jax.__version__}")
    for label, extra, strict in variants:
        math = "strict IEEE order" if strict else rows[0]["xla_math"]
        print(f"{label or 'rows'}: {' '.join(extra) or 'the defaults'}; XLA arithmetic: {math}")
    print(
        f"{'model':8} {'variant':7} {'dtype':8} {'N':>7} {'steps':>6} {'wall s':>8} "
        f"{'p-steps/s':>11} {'compile s':>9} {'K':>3}"
        + (f" {'median':>11} {'spread':>6}" if args.repeats > 1 else "")
        + (" cost/elastic" if args.pieces else "")
    )
    for r in rows:
        print(
            f"{r['model']:8} {r['variant']:7} {r['dtype']:8} {r['n_particles']:7d} "
            f"{r['n_steps']:6d} {r['wall_s']:8.3f} {r['particle_steps_per_s']:11.3e} "
            f"{r['compile_s']:9.2f} {r['neighbour_capacity']:3d}"
            + (f" {r['median_particle_steps_per_s']:11.3e} {r['spread']:6.2f}"
               if args.repeats > 1 else "")
            + (f" {r['cost_vs_elastic']:12.2f}" if args.pieces else "")
        )
    by = {(r["model"], r["n_particles"], r["dtype"], r["variant"]): r for r in rows}
    for (m, n, dt, label), r in by.items():
        e = by.get(("elastic", n, dt, label))
        if m == "mixed" and e is not None:
            print(
                f"mixed / elastic cost at N~{n} {dt}{' ' + label if label else ''}: "
                f"{e['particle_steps_per_s'] / r['particle_steps_per_s']:.2f}x"
            )
        for other in ("versus", "strict"):
            v = by.get((m, n, dt, other))
            if not label and v is not None:
                print(f"{m} N~{n} {dt}: rows / {other} "
                      f"{r['particle_steps_per_s'] / v['particle_steps_per_s']:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
