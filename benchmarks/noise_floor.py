"""Noise floor of the speed/accuracy table: how far tiny parameter changes move the 45 deg result.

    python benchmarks/noise_floor.py [--json]        # 10 runs at dx 1 mm, ~8 min on 2 cores

The default 45 deg case at dx 1 mm to 0.5 % strain, then cohesion +-0.1 %, log10 k + 0.01,
CFL 0.15 / 0.45, and XSPH or damage off at CFL 0.3 and 0.15. Printed: peak stress, peak
strain, modulus, failed particles, and the crack-map Jaccard index (failed particles rasterised
on 2 mm cells) against the default run. A result
that moves far more under a setting than under the 0.1 % perturbations is the setting's effect,
not noise (docs/speed_accuracy.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

RUNS = [
    ("default", []),
    ("cohesion +0.1 %", ["material.cohesion_MPa=15.015"]),
    ("cohesion -0.1 %", ["material.cohesion_MPa=14.985"]),
    ("log10 k +0.01", ["material.weibull_log10_k=29.01"]),
    ("cfl 0.15", ["numerics.cfl=0.15"]),
    ("cfl 0.45", ["numerics.cfl=0.45"]),
    # which pieces make the result depend on the step (docs/speed_accuracy.md, CFL)
    ("xsph off", ["model.xsph=false"]),
    ("xsph off, cfl 0.15", ["model.xsph=false", "numerics.cfl=0.15"]),
    ("damage off", ["model.damage=false"]),
    ("damage off, cfl 0.15", ["model.damage=false", "numerics.cfl=0.15"]),
]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    from speed_accuracy import _jaccard, run_one  # same run and crack-map raster as the table

    rows, base = [], None
    for label, sets in RUNS:
        r = run_one(["specimen.dx_mm=1.0", *sets])  # to 0.5 % strain, as the table
        summ, cells = r["summary"], r["failed_cells"]
        base = cells if base is None else base
        rows.append({"run": label, "peak_stress_MPa": summ["peak_stress_MPa"],
                     "peak_strain": summ["peak_strain"], "modulus_GPa": summ["modulus_GPa"],
                     "failed": r["n_failed"], "crack_jaccard": _jaccard(cells, base)})
        if not args.json:
            r = rows[-1]
            print(f"{label:22s} peak {r['peak_stress_MPa']:7.3f} MPa at {r['peak_strain']:.5f}, "
                  f"E {r['modulus_GPa']:.3f} GPa, failed {r['failed']}, crack Jaccard vs "
                  f"default {r['crack_jaccard']:.2f}", flush=True)
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
