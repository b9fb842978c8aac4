"""Stability at the corners of the parameter space, one corner at a time from a tiny default case.

    python benchmarks/extremes.py            # every corner, base dx 1 mm (~25 min on 2 busy cores)
    python benchmarks/extremes.py --quick    # base dx 2 mm, 12 corners (~6 min)
    python benchmarks/extremes.py --json     # one JSON list of rows instead of the table

Base case: the default material and numerics on a tiny INTACT 10 x 20 mm specimen (the default
14 mm flaw does not fit), loaded to axial strain 0.006 (past the peak), float32, hard switches.
Each corner changes one thing (through `--set`-style overrides, so the case checks of `config`
apply): cohesion 0.1 / 100 MPa (residual 10 % of it), softening threshold 1e-6 / 0.5,
weibull_log10_k 0 / 100, weibull_m 0.5 / 100, platen friction 0 / 1, platen speed x0.1 / x10 of
0.2 m/s, coarse / fine dx, float64, smooth switches (model.sharpness 50).

Columns of a row:
  finished    the run reached its final strain (no guard fired)
  nan         a non-finite value appeared (the chunk loop's NaN guard, or the records' finite flag)
  guard       the runtime guard that stopped the run, if any (non-finite, speed, domain, capacity)
  peak_MPa    peak axial stress of the curve
  energy      max kinetic energy / external work after the platen ramp (quasi-static check)
  vmax_m_s    max particle speed over the run (Record.max_speed_m_s)
  grad_ok     d(mean axial stress)/d(cohesion_pa) and d/d(weibull_m) both finite (forward
              mode, jax.jvp, through the same chunked scan); the two values follow
              (dS/dc in MPa per MPa, dS/dm in MPa per unit m)
  wall_s      wall time of the corner (compile included)
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)  # float64 corner; float32 corners stay float32

BASE = [
    "flaws=[]",
    "specimen.width_mm=10",
    "specimen.height_mm=20",
    "specimen.dx_mm=1",
    "loading.final_strain=0.006",
    "numerics.record_every=20",
    "numerics.chunk_steps=100",
]

# name -> overrides on top of BASE (one corner at a time)
CORNERS: dict[str, list[str]] = {
    "default": [],
    "cohesion 0.1 MPa": ["material.cohesion_MPa=0.1", "material.residual_cohesion_MPa=0.01"],
    "cohesion 100 MPa": ["material.cohesion_MPa=100", "material.residual_cohesion_MPa=10"],
    "softening 1e-6": ["material.softening_threshold=1e-6"],
    "softening 0.5": ["material.softening_threshold=0.5"],
    "log10 k 0": ["material.weibull_log10_k=0"],
    "log10 k 100": ["material.weibull_log10_k=100"],
    "weibull m 0.5": ["material.weibull_m=0.5"],
    "weibull m 100": ["material.weibull_m=100"],
    "friction 0": ["loading.platen_friction=0"],
    "friction 1": ["loading.platen_friction=1"],
    "speed x0.1": ["loading.platen_speed_m_s=0.02"],
    "speed x10": ["loading.platen_speed_m_s=2"],
    "dx coarse": ["specimen.dx_mm=2.5"],
    "dx fine": ["specimen.dx_mm=0.5"],
    "float64": ["numerics.dtype=float64"],
    "sharpness 50": ["model.sharpness=50"],
}
QUICK = [
    "default", "cohesion 0.1 MPa", "cohesion 100 MPa", "softening 1e-6", "log10 k 100",
    "weibull m 0.5", "weibull m 100", "friction 1", "speed x10", "dx coarse", "float64",
    "sharpness 50",
]
FINE_DX = {1.0: 0.5, 2.0: 1.0}  # base dx -> the fine corner


@functools.cache
def _jit_simulate():
    from rocksph_jax.sph.compile_options import jit
    from rocksph_jax.sph.integrate import simulate

    return jit(simulate, static_argnums=(0, 3))


def _mean_stress(model, params, state, n_steps, chunk):
    """Mean axial stress (MPa) of the curve from a chunked scan (jittable chunks, jvp-able)."""
    jit_simulate = _jit_simulate()
    total = 0.0
    for _ in range(n_steps // chunk):
        state, rec = jit_simulate(model, params, state, chunk)
        total = total + rec.top_force_n_m.sum()
    return total / (n_steps // model.record_every) / model.width_m / 1e6


def run_corner(name: str, sets: list[str], base: list[str] = BASE, grad: bool = True) -> dict:
    """Run one corner; returns a row (see the module docstring)."""
    from rocksph_jax.case import config
    from rocksph_jax.run import chunks
    from rocksph_jax.run.records import record_to_curve
    from rocksph_jax.sph.integrate import initial_state

    t0 = time.perf_counter()
    case = config.load_case(None, [*base, *sets])
    setup = config.build(case)
    chunk = setup.chunk_steps
    n_steps = chunk * math.ceil(setup.n_steps / chunk)  # whole chunks: one compile per model
    state0 = initial_state(
        setup.model, setup.params, setup.particles.X0, setup.particles.edge_weight
    )
    row: dict = {"corner": name, "n_particles": setup.particles.n, "n_steps": n_steps,
                 "dtype": setup.model.dtype}
    guard, kind = "", ""
    try:
        out = chunks.run_chunked(setup.model, setup.params, state0, n_steps, chunk_steps=chunk,
                                 progress=False)
        model, records, finished = out.model, out.records, True
    except chunks.SimulationError as err:
        guard, kind, records, finished = str(err), err.kind, err.records, False
        model = err.model or setup.model
    row["finished"] = finished
    row["guard"] = kind
    row["guard_message"] = guard
    if records is None or len(np.asarray(records.time_s)) == 0:
        row.update(nan=kind == "non-finite", peak_MPa=float("nan"),
                   energy=float("nan"), vmax_m_s=float("nan"))
    else:
        curve = record_to_curve(model, records)
        after = curve["time_s"] > float(setup.params.ramp_time_s)
        ke, w = curve["kinetic_energy"][after], curve["external_work"][after]
        ratio = ke / np.where(w > 0, w, np.nan)
        row["nan"] = bool(not np.all(np.asarray(records.finite))) or kind == "non-finite"
        row["peak_MPa"] = float(np.nanmax(curve["axial_stress_MPa"]))
        row["energy"] = float(np.nanmax(ratio)) if np.any(np.isfinite(ratio)) else float("nan")
        row["vmax_m_s"] = float(np.nanmax(np.asarray(records.max_speed_m_s, np.float64)))
    if grad and finished:
        p0 = setup.params

        def f(x):
            params = p0.replace(cohesion_pa=x[0], weibull_m=x[1])
            return _mean_stress(model, params, state0, n_steps, chunk)

        x0 = jax.numpy.stack([p0.cohesion_pa, p0.weibull_m])
        eye = np.eye(2, dtype=x0.dtype)  # forward mode, one jvp per parameter (one compile)
        g = np.array([float(jax.jvp(f, (x0,), (jax.numpy.asarray(e),))[1]) for e in eye])
        row["grad_ok"] = bool(np.all(np.isfinite(g)))
        row["d_dcohesion_MPa_per_MPa"] = float(g[0] * 1e6)
        row["d_dweibull_m_MPa"] = float(g[1])
    else:
        row["grad_ok"] = None
        row["d_dcohesion_MPa_per_MPa"] = row["d_dweibull_m_MPa"] = float("nan")
    row["wall_s"] = round(time.perf_counter() - t0, 2)
    return row


def corner_sets(name: str, base_dx: float) -> list[str]:
    sets = list(CORNERS[name])
    if name == "dx fine":
        sets = [f"specimen.dx_mm={FINE_DX[base_dx]}"]
    return sets


def table(rows: list[dict]) -> str:
    head = ("| corner | N | steps | finished | NaN | guard | peak MPa | KE/W max | v max m/s | "
            "grad finite | dS/dc | dS/dm | wall s |")
    lines = [head, "|" + "---|" * 13]

    def g(v, fmt):
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

    for r in rows:
        lines.append(
            f"| {r['corner']} | {r['n_particles']} | {r['n_steps']} | "
            f"{'yes' if r['finished'] else 'no'} | {'yes' if r['nan'] else 'no'} | "
            f"{r['guard'] or '-'} | {g(r['peak_MPa'], '.2f')} | {g(r['energy'], '.3g')} | "
            f"{g(r['vmax_m_s'], '.3g')} | "
            f"{'-' if r['grad_ok'] is None else ('yes' if r['grad_ok'] else 'no')} | "
            f"{g(r['d_dcohesion_MPa_per_MPa'], '.3g')} | {g(r['d_dweibull_m_MPa'], '.3g')} | "
            f"{r['wall_s']:.1f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="base dx 2 mm and fewer corners")
    ap.add_argument("--json", action="store_true", help="print one JSON list of rows")
    ap.add_argument("--no-grad", action="store_true", help="skip the gradient column")
    ap.add_argument("--only", help="comma-separated corner names")
    args = ap.parse_args(argv)
    base_dx = 2.0 if args.quick else 1.0
    base = [s if not s.startswith("specimen.dx_mm=") else f"specimen.dx_mm={base_dx}"
            for s in BASE]
    names = args.only.split(",") if args.only else (QUICK if args.quick else list(CORNERS))
    rows = []
    for name in names:
        row = run_corner(name, corner_sets(name, base_dx), base, grad=not args.no_grad)
        rows.append(row)
        if not args.json:
            print(f"{name}: done in {row['wall_s']:.1f} s", file=sys.stderr)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(f"base: 10 x 20 mm intact, dx {base_dx} mm, final strain 0.006, float32, hard "
              f"switches; device {jax.devices()[0].device_kind}")
        print(table(rows))
        for r in rows:
            if r["guard_message"]:
                print(f"  {r['corner']}: {r['guard_message']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
