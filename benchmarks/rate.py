"""Loading-rate study: peak, crack initiation and inertia against the platen speed (both forms).

    python benchmarks/rate.py                 # 20 x 40 mm, dx 1 mm, 0.02 ... 2 m/s, 4 seeds
    python benchmarks/rate.py --quick         # dx 2 mm, 0.1 / 0.5 / 2 m/s, 2 seeds (~ 2 min CPU)
    python benchmarks/rate.py --speeds 0.02,0.2,2 --seeds 8 --json

The 20 x 40 mm specimen with an 8 mm flaw at 45 deg (benchmarks/heterogeneity.py's --small
case), CFL 0.3, float32, to `--final-strain` (default 0.8 %, past the peak at every speed). For
each platen speed: the paper's continuum Grady-Kipp ("none", log10 k 29) and the flaw form
("weibull", log10 k 33, seeds 0 .. N-1). Rows: speed, axial strain rate (speed / height), form,
peak mean and std (MPa), strain at the peak, crack initiation stress (the first chunk with a
failed particle), kinetic energy / external work at the peak and its pre-peak maximum, wall s.
After the table, per form: the rate exponent d ln(peak) / d ln(rate) between consecutive
speeds and by least squares over the slowest four, the analytic exponent of the continuum
tensile strength 3 / (m + 3), and the largest speed below which the kinetic energy stays under
2 % of the external work before the peak (summary.json's `quasi_static`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from heterogeneity import SMALL, _row

from rocksph_jax.report.metrics import QUASI_STATIC_KE_FRACTION as KE_LIMIT


def _sets(dx_mm: float, speed: float, final_strain: float, extra: list[str]) -> list[str]:
    return [f"specimen.dx_mm={dx_mm}", f"loading.platen_speed_m_s={speed}",
            f"loading.final_strain={final_strain}", "numerics.chunk_steps=500", *SMALL, *extra]


def _inertia(results) -> tuple[float, float]:
    """Mean over members of KE / W at the peak and of its largest value before the peak
    (`report.metrics.curve_summary`'s `max_ke_over_work_pre_peak`, from a quarter of the peak
    strain on, past the start-up ramp: the number every run's summary.json reports)."""
    from rocksph_jax.report.metrics import curve_summary

    at_peak, pre = [], []
    for r in results:
        c = r.curve
        k = int(np.argmax(c["axial_stress_MPa"]))
        ke, w = float(c["kinetic_energy"][k]), float(c["external_work"][k])
        at_peak.append(ke / w if w > 0 else float("nan"))
        pre.append(curve_summary(c)["max_ke_over_work_pre_peak"])
    return float(np.mean(at_peak)), float(np.mean(pre))


def measure(dx_mm: float, speed: float, final_strain: float, n_seeds: int) -> list[dict]:
    from rocksph_jax import build, load_case
    from rocksph_jax.run import batch

    height_m = 0.040
    forms = [("none", 29.0, [None]), ("weibull", 33.0, list(range(n_seeds)))]
    rows = []
    for form, log10_k, seeds in forms:
        extra = [f"material.weibull_log10_k={log10_k}"]
        if form == "weibull":
            extra.append('material.heterogeneity="weibull"')
        setups = [build(load_case(None, _sets(dx_mm, speed, final_strain,
                                              extra + ([] if s is None else
                                                       [f"material.seed={s}"]))))
                  for s in seeds]
        t0 = time.perf_counter()
        res = batch.run_batch(setups, snapshots=0)
        row = _row(dx_mm, form, log10_k, res, time.perf_counter() - t0)
        row["ke_over_work_at_peak"], row["ke_over_work_pre_peak_max"] = _inertia(res)
        row["peaks_MPa"] = [float(np.max(r.curve["axial_stress_MPa"])) for r in res]
        rows.append({"speed_m_s": speed, "strain_rate_1_s": speed / height_m, **row})
    return rows


def exponents(rows: list[dict], form: str) -> dict:
    """d ln(peak) / d ln(rate) between consecutive speeds (of the mean peak, and paired: the
    mean and standard error over seeds of each seed's own exponent, the same rock at both
    speeds), the least-squares slope over the slowest four, and the largest speed with
    KE / W < KE_LIMIT before the peak."""
    sel = sorted((r for r in rows if r["kind"] == form), key=lambda r: r["speed_m_s"])
    lr = np.log([r["strain_rate_1_s"] for r in sel])
    lp = np.log([r["peak_mean_MPa"] for r in sel])
    local = list(np.diff(lp) / np.diff(lr))
    per_seed = np.log(np.array([r["peaks_MPa"] for r in sel]))  # (speeds, seeds)
    paired = np.diff(per_seed, axis=0) / np.diff(lr)[:, None]
    n = paired.shape[1]
    paired_se = (paired.std(axis=1, ddof=1) / np.sqrt(n) if n > 1
                 else np.full(len(paired), np.nan))
    slow = slice(0, min(4, len(sel)))
    fit = float(np.polyfit(lr[slow], lp[slow], 1)[0]) if len(sel) >= 2 else float("nan")
    quiet = [r["speed_m_s"] for r in sel if r["ke_over_work_pre_peak_max"] < KE_LIMIT]
    below = None
    for r in sel:  # the largest speed such that it and every slower one are quiet
        if r["speed_m_s"] not in quiet:
            break
        below = r["speed_m_s"]
    return {"form": form, "local_exponents": [float(x) for x in local],
            "paired_exponents": [float(x) for x in paired.mean(axis=1)],
            "paired_exponents_se": [float(x) for x in paired_se],
            "slow_exponent": fit, "inertia_free_below_m_s": below}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="dx 2 mm, 3 speeds, 2 seeds")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--dx", type=float, default=1.0, help="particle spacing (mm)")
    ap.add_argument("--speeds", default="0.02,0.05,0.1,0.2,0.5,1,2",
                    help="comma-separated platen speeds (m/s)")
    ap.add_argument("--seeds", type=int, default=4, help="flaw-form ensemble size (>= 2)")
    ap.add_argument("--final-strain", type=float, default=0.008, help="final axial strain (-)")
    args = ap.parse_args(argv)
    dx = 2.0 if args.quick else args.dx
    speeds = [0.1, 0.5, 2.0] if args.quick else [float(s) for s in args.speeds.split(",")]
    n = 2 if args.quick else args.seeds
    if n < 2:
        print("rate.py: --seeds must be >= 2", file=sys.stderr)
        return 2
    rows = []
    for v in speeds:
        new = measure(dx, v, args.final_strain, n)
        rows += new
        if not args.json:
            for r in new:
                print(f"v {v:5g} m/s  rate {r['strain_rate_1_s']:6.3g} /s  {r['kind']:8s} "
                      f"n {r['n']:2d}  peak {r['peak_mean_MPa']:6.2f} +- {r['peak_std_MPa']:5.2f}"
                      f" MPa  strain {100 * r['strain_at_peak_mean']:.3f} %  crack init "
                      f"{r['crack_init_mean_MPa']:6.2f} MPa  KE/W peak "
                      f"{100 * r['ke_over_work_at_peak']:.2f} % (max pre-peak "
                      f"{100 * r['ke_over_work_pre_peak_max']:.2f} %)  {r['wall_s']} s",
                      flush=True)
    summary = [exponents(rows, f) for f in ("none", "weibull")]
    if args.json:
        print(json.dumps({"dx_mm": dx, "rows": rows, "exponents": summary}, indent=1))
        return 0
    print("analytic exponent of the continuum tensile strength 3 / (m + 3) = 0.25 (m = 9)")
    for s in summary:
        loc = ", ".join(f"{x:.3f}" for x in s["local_exponents"])
        pair = ", ".join(f"{x:.3f}+-{e:.3f}" for x, e in zip(s["paired_exponents"],
                                                            s["paired_exponents_se"], strict=True))
        print(f"{s['form']:8s} d ln peak / d ln rate: consecutive [{loc}]; paired over seeds "
              f"[{pair}]; slowest four "
              f"{s['slow_exponent']:.3f}; KE < {100 * KE_LIMIT:g} % of W before the peak up to "
              f"{s['inertia_free_below_m_s']} m/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
