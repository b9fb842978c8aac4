"""Convergence of the flawed-specimen curve in the time step (CFL) and the resolution (dx).

    python benchmarks/convergence.py --quick   # dx 2 mm, CFL 0.45 / 0.3 / 0.15, 45 deg flaw
    python benchmarks/convergence.py           # CFL 0.45 / 0.3 / 0.15 / 0.075 x dx 2 / 1 / 0.5 mm
                                               # x flaws at 45 (default), 0 and 60 deg
    python benchmarks/convergence.py --json    # one JSON list of rows
    python benchmarks/convergence.py --dx 0.5 --cfl 0.3,0.15 --angles 45 --rows rows.jsonl
                                               # a part of the full grid; rows appended to
                                               # rows.jsonl, and runs already there skipped

Per run (the default case otherwise, final strain 0.5 %, past the peak of these cases): the peak
stress and the strain at the peak, the crack-initiation stress (axial stress when the first
particle fails in tension, resolved to one record), the stress at 1.5 x the peak strain, the
tensile- and shear-failed particle counts at the end, a stress-noise measure and the wall time
(compile included; a number measured while other work runs is contaminated). Noise: at the last
state before the peak, the RMS of sigma_yy minus its kernel-weighted local mean over the intact
particles (no damage above 0.01, no plastic strain) farther than 3 dx from a failed one, in MPa;
and the number of isolated failed particles (no failed particle within 1.5 dx); the same two at
the last snapshot (columns n_end, i_end).
Extra --set overrides apply to every run (e.g. --set numerics.xsph_eps=0).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

BASE = ["loading.final_strain=0.005"]


FULL_DX_MM = (2.0, 1.0, 0.5)
FULL_CFL = (0.45, 0.3, 0.15, 0.075)
FULL_ANGLES_DEG = (45.0, 0.0, 60.0)


def grid(quick: bool, dx_mm=None, cfl=None, angles_deg=None) -> list[tuple[float, float, float]]:
    """(dx_mm, cfl, flaw angle deg) of every run; dx_mm / cfl / angles_deg narrow the full grid."""
    if quick:
        return [(2.0, c, 45.0) for c in (0.45, 0.3, 0.15)]
    return [(d, c, a) for a in (angles_deg or FULL_ANGLES_DEG) for d in (dx_mm or FULL_DX_MM)
            for c in (cfl or FULL_CFL)]


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(","))


def _kernel_w(q: np.ndarray) -> np.ndarray:
    """Unnormalised cubic spline of q = r / h (the normalisation cancels in a weighted mean)."""
    return np.where(q < 2, np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, 0.25 * (2 - q) ** 3), 0.0)


def _noise(model, snap: dict, block: int = 2048) -> tuple[float, int]:
    """(RMS of sigma_yy about its local mean in intact regions, MPa; isolated failed count).

    Distances are taken in row blocks of `block` particles, so memory stays at block x N floats
    (dx 0.5 mm: 20,000 particles).
    """
    pos, syy = snap["positions"], snap["stress"][:, 1]
    failed = snap["fail_mode"] > 0
    damaged = failed | (snap["damage"] > 0.01) | (snap["plastic_strain"] > 0)
    h, dx, n = model.h_m, model.dx_m, len(syy)
    mean = np.empty(n)
    near_failed = np.zeros(n, bool)
    isolated_f = np.ones(n, bool)
    pf = pos[failed]
    for a in range(0, n, block):
        d = np.linalg.norm(pos[a:a + block, None, :] - pos[None, :, :], axis=-1)
        w = _kernel_w(d / h)
        mean[a:a + block] = (w @ syy) / w.sum(axis=1)
        if len(pf):
            df = np.linalg.norm(pos[a:a + block, None, :] - pf[None, :, :], axis=-1)
            near_failed[a:a + block] = (df < 3 * dx).any(axis=1)
            # a failed particle is isolated when no OTHER failed particle lies within 1.5 dx
            isolated_f[a:a + block] = (df < 1.5 * dx).sum(axis=1) <= 1
    intact = ~damaged & ~near_failed
    rms = float(np.sqrt(np.mean((syy - mean)[intact] ** 2)) / 1e6) if intact.any() else np.nan
    isolated = int(np.sum(isolated_f & failed))
    return rms, isolated


def _crack_init_mpa(curve: dict) -> float | None:
    """Axial stress (MPa) at the first record with a tensile-failed particle (fail mode 1,
    D >= 0.5 first), to one record interval; None if none failed in tension."""
    hit = np.nonzero(np.nan_to_num(curve["tensile_failed"]) > 0)[0]
    return float(curve["axial_stress_MPa"][hit[0]]) if hit.size else None


def run_one(dx_mm: float, cfl: float, angle_deg: float, sets: list[str]) -> dict:
    from rocksph_jax import build, initial_state, load_case, record_to_curve, run_chunked

    s = build(load_case(None, [*BASE, f"specimen.dx_mm={dx_mm}", f"numerics.cfl={cfl}",
                               f"flaws.0.angle_deg={angle_deg}", *sets]))
    st = initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    every = s.model.record_every
    t0 = time.perf_counter()
    out = run_chunked(s.model, s.params, st, s.n_steps, chunk_steps=every * 25,
                      snapshot_every=every * 5, progress=False)
    wall = time.perf_counter() - t0
    c = record_to_curve(out.model, out.records)
    sy, e, t = c["axial_stress_MPa"], c["axial_strain"], c["time_s"]
    k = int(np.argmax(sy))
    snaps = out.snapshots
    pre = [sn for sn in snaps if sn["time_s"] <= t[k]] or snaps[:1]
    rms, isolated = _noise(s.model, pre[-1])
    rms_end, isolated_end = _noise(s.model, snaps[-1])
    fm = snaps[-1]["fail_mode"]
    e15 = 1.5 * e[k]
    return {
        "flaw_deg": angle_deg, "dx_mm": dx_mm, "cfl": cfl, "dt_s": float(s.params.dt_s),
        "steps": s.n_steps, "peak_MPa": float(sy[k]), "peak_strain": float(e[k]),
        "crack_init_MPa": _crack_init_mpa(c),
        "stress_1p5_MPa": float(np.interp(e15, e, sy)) if e15 <= e[-1] else None,
        "n_tensile": int(np.sum(fm == 1)), "n_shear": int(np.sum(fm == 2)),
        "noise_rms_MPa": rms, "isolated_failed": isolated,
        "noise_rms_end_MPa": rms_end, "isolated_failed_end": isolated_end, "wall_s": wall,
    }


def _fmt(x, f: str) -> str:
    return "-" if x is None else format(x, f)


def _print(rows: list[dict]) -> None:
    print(f"{'flaw':>5} {'dx':>5} {'cfl':>6} {'peak':>7} {'e_pk %':>7} {'init':>7} "
          f"{'1.5 e':>7} {'tens':>5} {'shear':>5} {'noise':>6} {'isol':>5} {'n_end':>6} "
          f"{'i_end':>5} {'wall s':>7}")
    for r in rows:
        print(f"{r['flaw_deg']:>5.0f} {r['dx_mm']:>5.2f} {r['cfl']:>6.3f} {r['peak_MPa']:>7.2f} "
              f"{100 * r['peak_strain']:>7.3f} {_fmt(r['crack_init_MPa'], '7.2f')} "
              f"{_fmt(r['stress_1p5_MPa'], '7.2f')} {r['n_tensile']:>5d} {r['n_shear']:>5d} "
              f"{r['noise_rms_MPa']:>6.2f} {r['isolated_failed']:>5d} "
              f"{r['noise_rms_end_MPa']:>6.2f} {r['isolated_failed_end']:>5d} {r['wall_s']:>7.1f}")


def _read_rows(path: str | None, sets: list[str]) -> dict:
    """Rows of an earlier --rows file with the same --set list, keyed by (dx, CFL, angle), in
    the form `run_one` returns them (without the file's "sets" field)."""
    if not path or not Path(path).exists():
        return {}
    rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
    return {(r["dx_mm"], r["cfl"], r["flaw_deg"]): {k: v for k, v in r.items() if k != "sets"}
            for r in rows if r.get("sets") == sets}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--dx", type=_floats, help="dx values (mm), comma-separated (full grid)")
    ap.add_argument("--cfl", type=_floats, help="CFL values, comma-separated (full grid)")
    ap.add_argument("--angles", type=_floats, help="flaw angles (deg), comma-separated")
    ap.add_argument("--rows", help="JSON-lines file: rows appended as they finish; runs "
                    "already in it (same dx, CFL, angle and --set) are read, not rerun")
    args = ap.parse_args(argv)
    done = _read_rows(args.rows, args.sets)
    rows = []
    for key in grid(args.quick, args.dx, args.cfl, args.angles):
        if key in done:
            row = done[key]
        else:
            row = run_one(*key, args.sets)
            if args.rows:
                with open(args.rows, "a") as f:
                    f.write(json.dumps({**row, "sets": args.sets}) + "\n")
        rows.append(row)
        if not args.json:
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        _print(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
