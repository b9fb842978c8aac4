"""What the persistent compilation cache saves: the same `rocksph run` twice, each in a fresh
process, with a fresh cache folder (first run: compile and fill; second: load).

    python benchmarks/compile_cache.py            # the default case at dx 2 mm (~1,250 particles)
    python benchmarks/compile_cache.py --quick    # a 20 x 40 mm specimen at dx 2 mm, 0.3 % strain
    python benchmarks/compile_cache.py --json     # one JSON list of rows instead of the table

Rows: run (first / second / off), process_s (wall time of the whole process, import and
compile included), cache_entries, and second / first.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FULL = ["--set", "specimen.dx_mm=2"]
QUICK = ["--set", "specimen.width_mm=20", "--set", "specimen.height_mm=40", "--set",
         "specimen.dx_mm=2", "--set", "flaws=[]", "--set", "loading.final_strain=0.003"]


def _one(args: list[str], out: Path, env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "rocksph_jax.cli", "run", *args, "--out", str(out),
                    "--no-figures", "--quiet", "--snapshots", "0"], env=env, check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    args = QUICK if a.quick else FULL
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        env = {**os.environ, "ROCKSPH_COMPILE_CACHE": "on", "ROCKSPH_COMPILE_CACHE_DIR": str(cache)}
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        for name in ("first", "second"):
            wall = _one(args, Path(tmp) / name, env)
            rows.append({"run": name, "process_s": wall,
                         "cache_entries": sum(1 for p in cache.rglob("*") if p.is_file())})
        off = {**env, "ROCKSPH_COMPILE_CACHE": "off"}
        rows.append({"run": "off", "process_s": _one(args, Path(tmp) / "off", off),
                     "cache_entries": 0})
    ratio = rows[1]["process_s"] / rows[0]["process_s"]
    if a.json:
        print(json.dumps({"rows": rows, "second_over_first": ratio}))
        return 0
    print(f"{'run':<8} {'process_s':>10} {'cache_entries':>14}")
    for r in rows:
        print(f"{r['run']:<8} {r['process_s']:>10.1f} {r['cache_entries']:>14d}")
    print(f"second / first = {ratio:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
