"""A study's results: the summary row of each point (`summarise`), stored per point in
`result.json`, and the study-wide `summary.csv`, `summary.md` and figures (`collect`)."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rocksph_jax import io
from rocksph_jax.case import config
from rocksph_jax.report.metrics import curve_summary, lab_summary
from rocksph_jax.studies.ensemble import write_ensemble
from rocksph_jax.studies.figures import _num, plot_curves, plot_damage_maps, plot_trend
from rocksph_jax.studies.spec import SUMMARY_COLUMNS, Point, Study, _toml_inline

__all__ = ["StudyResult", "summarise", "collect", "summary_markdown", "FRICTION_KEYS"]

@dataclasses.dataclass
class StudyResult:
    study: Study
    out_dir: Path
    rows: list[dict]  # one per point with a result, in point order
    pending: list[str]  # points without a result yet
    files: list[Path]
    wall_s: float


def _interp_time(curve: Mapping[str, np.ndarray], t: float, col: str) -> float:
    return float(np.interp(t, curve["time_s"], curve[col]))


FRICTION_KEYS = ("friction_inward", "friction_opposes_slip", "contact_outward_mm",
                 "friction_mobilised")


def summarise(point: Point, info: Mapping[str, Any], curve: Mapping[str, np.ndarray],
              first_failure_steps: Sequence[int] | None, chunk_stats: Sequence[Mapping]
              ) -> dict[str, Any]:
    """The summary row of one point from its stored run data (so a changed definition of a
    column is recomputed by `collect` without rerunning). `info`: n_particles, n_steps,
    wall_s, mode, error, dt_s."""
    row: dict[str, Any] = {"point": point.name}
    row.update({k: _toml_inline(v) if isinstance(v, list | dict) else v
                for k, v in point.values.items()})
    base = {c: float("nan") for c in SUMMARY_COLUMNS}
    err = info.get("error")
    base.update(n_particles=info["n_particles"], n_steps=info["n_steps"], wall_s=info["wall_s"],
                mode=info["mode"], status="ok" if not err else f"stopped: {err}")
    dt = float(info["dt_s"])
    if len(curve["axial_strain"]) >= 2:
        onset = None
        if first_failure_steps is not None:
            lo, hi = first_failure_steps
            onset = _interp_time(curve, hi * dt, "axial_strain")
        s = curve_summary(curve, damage_onset_strain=onset)
        base.update({k: v for k, v in s.items() if k in base})
        lab = lab_summary(curve, first_failure_strain=onset)
        base.update({k: float("nan") if v is None else v for k, v in lab.items() if k in base})
        if onset is not None:
            s_lo = _interp_time(curve, lo * dt, "axial_stress_MPa")
            base["crack_initiation_window_MPa"] = s["crack_initiation_stress_MPa"] - s_lo
        # platen friction: averaged over the pre-peak loading (10-90 % of the peak stress)
        stress = np.asarray(curve["axial_stress_MPa"])
        ipk = int(np.argmax(stress))
        t_peak, peak = float(curve["time_s"][ipk]), float(stress[ipk])
        pre = [st for st in chunk_stats if "friction_inward" in st
               and st["step"] * dt <= t_peak * (1 + 1e-12)
               and 0.1 * peak <= _interp_time(curve, st["step"] * dt, "axial_stress_MPa")
               <= 0.9 * peak]
        for k in FRICTION_KEYS:
            vals = np.array([float(st[k]) for st in pre], float)
            vals = vals[np.isfinite(vals)]
            if vals.size:
                base[k] = float(vals.min() if k == "friction_opposes_slip" else vals.mean())
    if chunk_stats:
        base["n_tensile"] = chunk_stats[-1]["n_tensile"]
        base["n_shear"] = chunk_stats[-1]["n_shear"]
    row.update(base)
    return row


def stored_row(out: Path, point: Point, recompute: bool = False) -> dict | None:
    """The stored result row of a point (None if it has none for this very case);
    `recompute`: rebuild it from the stored curve and chunk data with `summarise`."""
    d = out / "runs" / point.name
    f = d / "result.json"
    if not f.is_file():
        return None
    try:
        data = json.loads(f.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if data.get("case_toml") != config.case_to_toml(point.case):
        return None
    if not recompute or not (d / "stress_strain.csv").is_file():
        return data["row"]
    info = data.get("info")
    if info is None:  # results written before `info` was stored
        r = data["row"]
        info = {"n_particles": r["n_particles"], "n_steps": r["n_steps"], "wall_s": r["wall_s"],
                "mode": r["mode"], "error": None if r["status"] == "ok" else r["status"],
                "dt_s": config.build(point.case).dt_s}
    first = data.get("first_failure_steps")
    return summarise(point, info, io.read_curve_csv(d / "stress_strain.csv"), first,
                     data.get("chunk_stats", []))


def collect_rows(study: Study, out: Path, recompute: bool = False) -> StudyResult:
    rows, pending = [], []
    for p in study.points:
        r = stored_row(out, p, recompute)
        (rows.append(r) if r is not None else pending.append(p.name))
    return StudyResult(study, out, rows, pending, [], 0.0)


def collect(study: Study, out_dir: str | Path) -> StudyResult:
    """Gather every point's result.json and write summary.csv, summary.md, curves.png and
    trend.png (points still without a result are listed in `pending`)."""
    out = Path(out_dir)
    res = collect_rows(study, out, recompute=True)
    if not res.rows:
        return res
    curves = {}
    for r in res.rows:
        f = out / "runs" / r["point"] / "stress_strain.csv"
        if f.is_file():
            curves[r["point"]] = io.read_curve_csv(f)
    _common_modulus(res.rows, curves)
    cols = ["point", *study.keys, *SUMMARY_COLUMNS]
    with io.atomic_path(out / "summary.csv") as tmp, open(tmp, "w", newline="") as f:
        f.write(f"# rocksph_jax study {study.name!r}: {study.description}\n")
        f.write("# stresses MPa compression positive, strains fractions, modulus GPa; crack "
                "initiation = stress at the end of the first chunk with a failed particle\n")
        w = csv.DictWriter(f, cols, extrasaction="ignore")
        w.writeheader()
        for r in res.rows:
            w.writerow(r)
    with io.atomic_path(out / "summary.md") as tmp:
        tmp.write_text(summary_markdown(study, res.rows))
    files = [out / "summary.csv", out / "summary.md"]
    if curves:
        files.append(plot_curves(study, res.rows, curves, out / "curves.png"))
        files.append(plot_trend(study, res.rows, out / "trend.png"))
    files += write_ensemble(study, res.rows, curves, out)  # a seed sweep: mean curve, stats
    maps = plot_damage_maps(study, res.rows, out, out / "damage_maps.png")
    if maps is not None:
        files.append(maps)
    res.files = files
    return res


def _common_modulus(rows: list[dict], curves: Mapping[str, Mapping[str, np.ndarray]]) -> None:
    """`modulus_common_GPa`: the pre-peak slope over ONE stress window for every point, 10-50 %
    of the smallest peak in the study, so moduli compare like with like (the per-run
    `modulus_GPa` window, 10-50 % of its own peak, moves with the peak)."""
    peaks = [_num(r["peak_stress_MPa"]) for r in rows if r["point"] in curves]
    peaks = [p for p in peaks if math.isfinite(p) and p > 0]
    for r in rows:
        r["modulus_common_GPa"] = float("nan")
    if not peaks:
        return
    lo, hi = 0.1 * min(peaks), 0.5 * min(peaks)
    for r in rows:
        c = curves.get(r["point"])
        if c is None:
            continue
        e, s = np.asarray(c["axial_strain"]), np.asarray(c["axial_stress_MPa"])
        sel = (np.arange(len(s)) <= int(np.argmax(s))) & (s >= lo) & (s <= hi)
        if sel.sum() >= 2:
            r["modulus_common_GPa"] = float(np.polyfit(e[sel], s[sel], 1)[0] / 1e3)


def summary_markdown(study: Study, rows: Sequence[Mapping[str, Any]]) -> str:
    """The summary as a Markdown table (the columns a reader compares)."""
    cols = [*study.keys, "peak_stress_MPa", "peak_strain", "modulus_GPa",
            "modulus_common_GPa", "crack_initiation_stress_MPa", "n_tensile", "n_shear"]
    if any(np.isfinite(_num(r.get("friction_inward"))) for r in rows):
        cols += ["friction_inward", "friction_opposes_slip"]
    heads = {"peak_stress_MPa": "peak (MPa)", "peak_strain": "strain at peak (%)",
             "modulus_GPa": "modulus (GPa)", "modulus_common_GPa": "modulus, common window (GPa)",
             "crack_initiation_stress_MPa": "crack init. (MPa)",
             "n_tensile": "tensile", "n_shear": "shear", "friction_inward": "friction inward",
             "friction_opposes_slip": "opposes slip"}
    lines = ["| " + " | ".join(heads.get(c, f"`{c}`") for c in cols) + " |",
             "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c, "")
            if isinstance(v, float) and not math.isfinite(v):
                cells.append("-")
                continue
            if c == "peak_strain":
                v = f"{100 * float(v):.3f}"
            elif c in ("peak_stress_MPa", "crack_initiation_stress_MPa"):
                v = f"{float(v):.2f}"
            elif c in ("modulus_GPa", "modulus_common_GPa"):
                v = f"{float(v):.3f}"
            elif c in ("friction_inward", "friction_opposes_slip"):
                v = f"{float(v):+.2f}" if c == "friction_inward" else f"{float(v):.2f}"
            elif isinstance(v, float):
                v = f"{v:g}"
            cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"

