"""Speed vs accuracy on the 45 deg single-flaw case: one setting changed at a time.

    python benchmarks/speed_accuracy.py --quick   # coarse sweep, < 2 min on 2 cores
    python benchmarks/speed_accuracy.py           # dx 2 / 1.25 / 1 / 0.625 / 0.5 mm and the rest
    python benchmarks/speed_accuracy.py --json    # one JSON list of rows
    python benchmarks/speed_accuracy.py --plot docs/figures/pareto.png --save rows.json

For each run: wall time (compile excluded: a warm-up chunk of the same shape runs first), and the
relative error of the pre-peak modulus, peak stress and peak strain against the reference run
(the finest resolution of the sweep with the other settings at their defaults), plus the crack
pattern similarity: Jaccard index of the failed-particle maps rasterised on a 2 mm grid
("same" when >= 0.5). Settings: resolution dx, platen speed, dtype, CFL, smoothing sharpness,
h/dx. Final strain 0.5 % (past the peak of this case); the ramp and everything else as the
default case.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import numpy as np

BASE = ["loading.final_strain=0.005"]


def _sweeps(quick: bool) -> list[tuple[str, str, list[str]]]:
    dxs = [2.0, 1.25] if quick else [2.0, 1.25, 1.0, 0.625, 0.5]  # divisors of 50 and 100 mm
    coarse = "2.0" if quick else "1.0"
    rows = [("dx_mm", f"{d}", [f"specimen.dx_mm={d}"]) for d in dxs]
    speeds = [0.1, 0.5] if quick else [0.05, 0.1, 0.5, 1.0]
    rows += [("platen_speed_m_s", f"{v}", [f"specimen.dx_mm={coarse}",
                                           f"loading.platen_speed_m_s={v}"]) for v in speeds]
    rows += [("dtype", "float64", [f"specimen.dx_mm={coarse}", 'numerics.dtype="float64"'])]
    rows += [("cfl", f"{c}", [f"specimen.dx_mm={coarse}", f"numerics.cfl={c}"])
             for c in ([0.15] if quick else [0.15, 0.45])]
    rows += [("sharpness", f"{s}", [f"specimen.dx_mm={coarse}", f"model.sharpness={s}"])
             for s in ([100] if quick else [30, 100, 300])]
    rows += [("h_over_dx", f"{h}", [f"specimen.dx_mm={coarse}", f"numerics.h_over_dx={h}"])
             for h in ([1.5] if quick else [1.2, 1.5])]
    return rows


def run_one(sets: list[str]) -> dict:
    from rocksph_jax import build, initial_state, load_case, record_to_curve, run_chunked
    from rocksph_jax.report.metrics import curve_summary

    s = build(load_case(None, [*BASE, *sets]))
    st = initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    chunk = s.chunk_steps
    run_chunked(s.model, s.params, st, chunk, chunk_steps=chunk, progress=False)  # compile
    t0 = time.perf_counter()
    out = run_chunked(s.model, s.params, st, s.n_steps, chunk_steps=chunk, progress=False)
    wall = time.perf_counter() - t0
    curve = record_to_curve(out.model, out.records)
    summ = curve_summary(curve)
    pos = np.asarray(out.state.positions)
    failed = np.asarray(out.state.fail_mode) > 0
    return {"n_particles": s.particles.n, "n_steps": s.n_steps, "wall_s": wall,
            "summary": summ, "failed_cells": _raster(pos[failed]), "n_failed": int(failed.sum())}


def _raster(pos: np.ndarray, cell: float = 0.002) -> set[tuple[int, int]]:
    return {(int(x // cell), int(y // cell)) for x, y in pos}


def _jaccard(a: set, b: set) -> float:
    return len(a & b) / max(len(a | b), 1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--plot", help="write the Pareto plot (error vs time) to this PNG")
    ap.add_argument("--save", help="also write the rows as JSON to this file")
    ap.add_argument("--from-json", metavar="ROWS.json",
                    help="reprint the table / redraw the plot from rows saved with --save")
    args = ap.parse_args(argv)
    if args.from_json:
        with open(args.from_json, encoding="utf-8") as fh:
            rows = json.load(fh)
        _print(rows, "(from " + args.from_json + ")")
        if args.plot:
            _pareto(rows, args.plot)
        return 0
    jax.config.update("jax_enable_x64", True)  # the dtype row needs it; float32 rows stay f32
    results = []
    for setting, value, sets in _sweeps(args.quick):
        r = run_one(sets)
        results.append((setting, value, r))
        if not args.json:
            print(f"  ran {setting}={value}: {r['n_particles']} particles, {r['wall_s']:.1f} s",
                  file=sys.stderr)
    ref = min((r for s, _, r in results if s == "dx_mm"), key=lambda r: -r["n_particles"])
    rs = ref["summary"]
    rows = []
    for setting, value, r in results:
        s = r["summary"]
        rows.append({
            "setting": setting, "value": value, "n_particles": r["n_particles"],
            "n_steps": r["n_steps"], "wall_s": round(r["wall_s"], 2),
            "modulus_GPa": s["modulus_GPa"], "peak_stress_MPa": s["peak_stress_MPa"],
            "peak_strain": s["peak_strain"],
            "modulus_err": abs(s["modulus_GPa"] / rs["modulus_GPa"] - 1),
            "peak_stress_err": abs(s["peak_stress_MPa"] / rs["peak_stress_MPa"] - 1),
            "peak_strain_err": abs(s["peak_strain"] / rs["peak_strain"] - 1),
            "crack_jaccard": _jaccard(r["failed_cells"], ref["failed_cells"]),
        })
    if args.save:
        with open(args.save, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)
    if args.json:
        print(json.dumps(rows))
    else:
        _print(rows, f"dx run with {ref['n_particles']} particles")
    if args.plot:
        _pareto(rows, args.plot)
    return 0


def _print(rows: list[dict], reference: str) -> None:
    print(f"reference: {reference}; device {jax.devices()[0].device_kind}")
    print(f"{'setting':17} {'value':>8} {'N':>6} {'steps':>6} {'wall s':>7} {'E GPa':>6} "
          f"{'peak MPa':>8} {'e_peak':>7} {'dE':>6} {'dS':>6} {'de':>6} {'crack J':>7}")
    for r in rows:
        print(f"{r['setting']:17} {r['value']:>8} {r['n_particles']:6d} {r['n_steps']:6d} "
              f"{r['wall_s']:7.1f} {r['modulus_GPa']:6.2f} {r['peak_stress_MPa']:8.2f} "
              f"{r['peak_strain']:7.5f} {r['modulus_err']:6.1%} {r['peak_stress_err']:6.1%} "
              f"{r['peak_strain_err']:6.1%} {r['crack_jaccard']:7.2f}")


def _pareto(rows, path) -> None:
    """Two panels, error vs wall time: pre-peak modulus and peak stress, one colour per setting;
    the reference run (error 0 by definition) is the dashed line at its wall time."""
    from matplotlib.figure import Figure

    ref = [r for r in rows if r["modulus_err"] == 0 and r["peak_stress_err"] == 0]
    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, 2, sharex=True)
    for ax, key, label in zip(axes, ("modulus_err", "peak_stress_err"),
                              ("pre-peak modulus", "peak stress"), strict=True):
        for setting in sorted({r["setting"] for r in rows}):
            sel = [r for r in rows if r["setting"] == setting and r not in ref]
            ax.scatter([r["wall_s"] for r in sel], [max(r[key], 1e-3) for r in sel],
                       label=setting)
            for r in sel:
                ax.annotate(r["value"], (r["wall_s"], max(r[key], 1e-3)), fontsize=7)
        for r in ref:
            ax.axvline(r["wall_s"], ls="--", c="0.5", lw=0.8)
            ax.annotate(f"reference {r['setting']} {r['value']}", (r["wall_s"], 1.2e-3),
                        fontsize=7, rotation=90, ha="right", va="bottom")
        ax.set(xscale="log", yscale="log", ylim=(1e-3, 1.0), xlabel="wall time (s, 2 CPU cores)",
               ylabel=f"{label} error vs the reference", title=f"45 deg flaw: {label}")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
