"""Seed ensembles of heterogeneous rock against the homogeneous peak, by dx.

    python benchmarks/heterogeneity.py                 # dx 2 and 1 mm, 8 seeds, 45 deg case
    python benchmarks/heterogeneity.py --quick         # dx 2 mm, 3 seeds (~ a few minutes, CPU)
    python benchmarks/heterogeneity.py --dx 2,1,0.5 --seeds 16 --small --json

For each dx: the homogeneous run (material.heterogeneity = "none", the paper's continuum
Grady-Kipp) at the default log10 k = 29 and at the ensemble's --log10-k, then --seeds runs with
heterogeneity "weibull" (seeds 0 .. N-1, one batch through `run.batch`: vmapped on an
accelerator, one after another on a CPU). Rows: dx_mm, kind, log10_k, n, peak mean and std
(ddof 1, MPa), min, max, strain at peak (mean), crack initiation stress (mean, MPa; the first
chunk with a failed particle), wall s. The case is the built-in 45 deg single-flaw case with
final strain 0.6 % (past the peak); --small uses the 20 x 40 mm specimen with an 8 mm flaw.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

SMALL = ["specimen.width_mm=20", "specimen.height_mm=40", "flaws.0.length_mm=8",
         "flaws.0.centre_mm=[10.0,20.0]"]


def _sets(dx_mm: float, small: bool, extra: list[str]) -> list[str]:
    return [f"specimen.dx_mm={dx_mm}", "loading.final_strain=0.006", "numerics.chunk_steps=200",
            *(SMALL if small else []), *extra]


def crack_init_mpa(result) -> float:
    """Crack initiation stress (MPa) of a `run.batch` member: the curve's stress at the end of
    the first chunk with a failed particle; NaN if nothing failed."""
    from rocksph_jax.report.metrics import curve_summary

    if result.first_failure_steps is None:
        return float("nan")
    c = result.curve
    t = result.first_failure_steps[1] * float(result.params.dt_s)
    e0 = float(np.interp(t, c["time_s"], c["axial_strain"]))
    return curve_summary(c, damage_onset_strain=e0)["crack_initiation_stress_MPa"]


def _row(dx_mm, kind, log10_k, results, wall_s) -> dict:
    peaks, strains, inits = [], [], []
    for r in results:
        c = r.curve
        k = int(np.argmax(c["axial_stress_MPa"]))
        peaks.append(float(c["axial_stress_MPa"][k]))
        strains.append(float(c["axial_strain"][k]))
        if r.first_failure_steps is not None:
            inits.append(crack_init_mpa(r))
    p = np.asarray(peaks)
    return {
        "dx_mm": dx_mm, "kind": kind, "log10_k": log10_k, "n": len(p),
        "peak_mean_MPa": float(p.mean()), "peak_std_MPa": float(p.std(ddof=1)) if len(p) > 1
        else float("nan"), "peak_min_MPa": float(p.min()), "peak_max_MPa": float(p.max()),
        "strain_at_peak_mean": float(np.mean(strains)),
        "crack_init_mean_MPa": float(np.mean(inits)) if inits else float("nan"),
        "n_particles": int(results[0].state.n), "wall_s": round(wall_s, 1),
    }


def measure(dx_mm: float, n_seeds: int, log10_k: float, small: bool, default_k: bool = True
            ) -> list[dict]:
    from rocksph_jax import build, load_case
    from rocksph_jax.run import batch

    rows = []
    for k in sorted({29.0, log10_k} if default_k else {log10_k}):
        t0 = time.perf_counter()
        s = build(load_case(None, _sets(dx_mm, small, [f"material.weibull_log10_k={k}"])))
        res = batch.run_batch([s], snapshots=0)
        rows.append(_row(dx_mm, "none", k, res, time.perf_counter() - t0))
    het = [f"material.weibull_log10_k={log10_k}", 'material.heterogeneity="weibull"']
    setups = [build(load_case(None, _sets(dx_mm, small, [*het, f"material.seed={i}"])))
              for i in range(n_seeds)]
    t0 = time.perf_counter()
    res = batch.run_batch(setups, snapshots=0)
    rows.append(_row(dx_mm, "weibull", log10_k, res, time.perf_counter() - t0))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="dx 2 mm, 3 seeds")
    ap.add_argument("--json", action="store_true", help="print one JSON list of rows")
    ap.add_argument("--dx", default="2,1", help="comma-separated dx values (mm)")
    ap.add_argument("--seeds", type=int, default=8, help="ensemble size (>= 2)")
    ap.add_argument("--log10-k", type=float, default=33.0, help="Weibull log10 k (m^-3)")
    ap.add_argument("--small", action="store_true", help="20 x 40 mm specimen, 8 mm flaw")
    ap.add_argument("--no-default-k", action="store_true",
                    help="skip the homogeneous run at the default log10 k = 29")
    args = ap.parse_args(argv)
    dxs = [2.0] if args.quick else [float(x) for x in args.dx.split(",")]
    n = 3 if args.quick else args.seeds
    if n < 2:
        print("heterogeneity.py: --seeds must be >= 2", file=sys.stderr)
        return 2
    rows = []
    for dx in dxs:
        new = measure(dx, n, args.log10_k, args.small, not args.no_default_k)
        rows += new
        if not args.json:
            for r in new:
                print(f"dx {r['dx_mm']:4g} mm  {r['kind']:8s} log10k {r['log10_k']:4g}  "
                      f"n {r['n']:2d}  peak {r['peak_mean_MPa']:6.2f} +- "
                      f"{r['peak_std_MPa']:5.2f} MPa "
                      f"[{r['peak_min_MPa']:.2f}, {r['peak_max_MPa']:.2f}]  strain "
                      f"{100 * r['strain_at_peak_mean']:.3f} %  crack init "
                      f"{r['crack_init_mean_MPa']:6.2f} MPa  N {r['n_particles']}  "
                      f"{r['wall_s']} s", flush=True)
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
