"""Parametric studies: a base case, a sweep over any case keys, one summary table and two figures.

A study file (TOML) has three parts::

    [study]
    name = "flaw_length"                       # default: the file name
    description = "Tan et al. 2024 section 6.1"
    base = "../single_flaw_45deg.toml"         # a case file, relative to this file; or an
                                               # inline [base] table; neither: the built-in case
    set = ["specimen.dx_mm=2"]                 # --set overrides applied to the base first
    mode = "grid"                              # "grid": every combination (last key fastest);
                                               # "zip": the i-th values of every key together
    batch = "auto"                             # "auto" | "vmap" | "loop" (see rocksph_jax.batch)
    snapshots = 4                              # particle snapshots kept per run (+ the last)
    figures = false                            # per-run figures (rocksph plot RUN.h5 redraws)
    trend = "flaws.0.length_mm"                # x axis of the trend plot (default: first key)

    [sweep]                                    # key (as in --set) -> list of values
    "flaws.0.length_mm" = [10.0, 14.0, 20.0, 26.0]

Sweep keys are the `--set` paths of `rocksph_jax.config` (`section.key`, `flaws.N.key`, or
`flaws` with a list of flaw arrays); every point is the base case with `set`, then the point's
values, then `meta.name = <study>-<point>` applied, and is validated in full before anything runs.

Running (`run_study`, `rocksph study STUDY.toml`): the points are grouped by what one compile
fixes (Model, particles, step count: `batch.group_setups`); points that differ only in Params
(material.*, loading.platen_friction, ...) run as one batch (`batch.run_batch`), the other
groups one after another; one progress bar covers the study. Outputs in the study folder:

* `runs/<point>/`: `run.h5` (curve, snapshots, restart state; `rocksph plot`, `rocksph export`
  and `rocksph run --restart` read it), `stress_strain.csv`, `case.toml`, `result.json` (the
  summary row; a point with a result for the same case is skipped on a rerun);
* `summary.csv` / `summary.md`: one row per point: peak strength, strain at peak, pre-peak
  modulus, crack initiation stress, failure counts, platen friction diagnostics;
* `curves.png` (every curve overlaid) and `trend.png` (peak strength and crack initiation
  stress, and modulus, against the trend key; one line per combination of the other keys).

Crack initiation stress: the curve stress at the end of the first host chunk (numerics.
chunk_steps steps) after which some particle has failed (fail_mode > 0, tensile or shear). It is
an upper bound, resolved to one chunk: `crack_initiation_window_MPa` is the stress change across
that chunk. A smaller `numerics.chunk_steps` in the study's `set` refines it at a small host cost.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import itertools
import json
import math
import os
import re
import sys
import tempfile
import time
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rocksph_jax import __version__, batch, config, io, runner
from rocksph_jax.analysis import curve_summary

__all__ = [
    "Point",
    "Study",
    "load_study",
    "study_from_dict",
    "run_study",
    "collect",
    "plan",
    "plot_curves",
    "plot_trend",
    "plot_damage_maps",
    "summarise",
    "add_parser",
    "SUMMARY_COLUMNS",
]

_STUDY_KEYS = {
    "name": str, "description": str, "base": str, "set": list, "mode": str, "batch": str,
    "snapshots": int, "figures": bool, "trend": str,
}
SUMMARY_COLUMNS = (
    "peak_stress_MPa", "peak_strain", "modulus_GPa", "crack_initiation_stress_MPa",
    "crack_initiation_strain", "crack_initiation_window_MPa", "final_stress_MPa",
    "stress_drop_fraction", "modulus_common_GPa", "n_tensile", "n_shear", "friction_inward",
    "friction_opposes_slip",
    "contact_outward_mm", "friction_mobilised", "max_ke_over_work_pre_peak", "n_particles",
    "n_steps", "wall_s", "mode", "status",
)


@dataclasses.dataclass
class Point:
    """One study point: its values of the sweep keys, the --set texts and the resolved case."""

    index: int
    name: str
    values: dict[str, Any]
    sets: list[str]
    case: dict[str, Any]


@dataclasses.dataclass
class Study:
    name: str
    description: str
    base_case: dict[str, Any]  # the resolved base case (set applied)
    base_source: str  # file path, "inline" or "built-in default"
    sweep: dict[str, list]
    mode: str = "grid"
    batch: str = "auto"
    snapshots: int = 4
    figures: bool = False
    trend: str = ""
    points: list[Point] = dataclasses.field(default_factory=list)

    @property
    def keys(self) -> list[str]:
        return list(self.sweep)


# ---- reading ----------------------------------------------------------------------------------


def _toml_inline(value: Any) -> str:
    """A value as inline TOML text (what `--set key=TEXT` parses back to the same value)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise ValueError(f"sweep value {value!r}: allowed finite numbers")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_inline(v) for v in value) + "]"
    if isinstance(value, Mapping):
        items = []
        for k, v in value.items():
            key = k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)
            items.append(f"{key} = {_toml_inline(v)}")
        return "{" + ", ".join(items) + "}"
    raise ValueError(f"sweep value {value!r} has the wrong type: allowed TOML values")


def _label_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list):
        return f"{len(v)}flaws" if all(isinstance(x, Mapping) for x in v) else "-".join(
            _label_value(x) for x in v)
    return str(v)


def _label(values: Mapping[str, Any]) -> str:
    parts = [f"{k.split('.')[-1]}={_label_value(v)}" for k, v in values.items()]
    return re.sub(r"[^A-Za-z0-9._=+-]", "_", "_".join(parts))


def _load_base(base: Any, base_dir: Path, sets: Sequence[str]) -> tuple[dict, str]:
    if base is None:
        return config.load_case(None, list(sets)), "built-in default"
    if isinstance(base, str):
        path = Path(base)
        if not path.is_absolute():
            path = base_dir / path
        return config.load_case(path, list(sets)), os.path.normpath(path)
    # inline [base] table: write it to a temporary case file so `load_case` applies the sets
    import tomli_w

    fd, tmp = tempfile.mkstemp(suffix=".toml", prefix="study_base_")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(tomli_w.dumps(dict(base)).encode())
        case = config.load_case(tmp, list(sets))
    finally:
        os.unlink(tmp)
    if "name" not in base.get("meta", {}):
        case["meta"]["name"] = "base"
    return case, "inline"


def study_from_dict(raw: Mapping[str, Any], *, base_dir: str | Path = ".", name: str = "study",
                    sets: Sequence[str] = ()) -> Study:
    """Build and validate a Study from the parsed TOML of a study file.

    `base_dir` resolves a relative `study.base`; `sets` are extra base-case overrides (after the
    file's own `study.set`). Every point's case is resolved and built here, so a bad key or
    value is reported before anything runs, naming the point.
    """
    unknown = sorted(set(raw) - {"study", "base", "sweep"})
    if unknown:
        raise ValueError(f"study: unknown section [{unknown[0]}]; allowed: [study], [base], "
                         "[sweep]")
    opts = dict(raw.get("study", {}))
    for k, v in opts.items():
        if k not in _STUDY_KEYS:
            raise ValueError(f"unknown key study.{k}; allowed keys: " + ", ".join(_STUDY_KEYS))
        want = _STUDY_KEYS[k]
        if not isinstance(v, want) or (want is int and isinstance(v, bool)):
            raise ValueError(f"study.{k} = {v!r} has the wrong type: expected {want.__name__}")
    if "base" in opts and "base" in raw:
        raise ValueError("study.base and an inline [base] table are both given: allowed one")
    base_sets = [str(s) for s in opts.get("set", [])] + list(sets)
    base_case, source = _load_base(raw.get("base", opts.get("base")), Path(base_dir), base_sets)
    sweep = raw.get("sweep", {})
    if not isinstance(sweep, Mapping) or not sweep:
        raise ValueError("study: [sweep] is missing or empty; expected key = [values, ...]")
    for k, v in sweep.items():
        if not isinstance(v, list) or not v:
            raise ValueError(f"sweep.{k} = {v!r}: expected a non-empty array of values")
    mode = opts.get("mode", "grid")
    if mode not in ("grid", "zip"):
        raise ValueError(f"study.mode = {mode!r} is out of range: allowed 'grid', 'zip'")
    batch.resolve_mode(opts.get("batch", "auto"))
    snapshots = opts.get("snapshots", 4)
    if snapshots < 0:
        raise ValueError(f"study.snapshots = {snapshots!r} is out of range: allowed >= 0")
    keys = list(sweep)
    trend = opts.get("trend", keys[0])
    if trend not in sweep:
        raise ValueError(f"study.trend = {trend!r}: allowed one of the sweep keys {keys}")
    study = Study(
        name=opts.get("name", name), description=opts.get("description", ""),
        base_case=base_case, base_source=source, sweep={k: list(v) for k, v in sweep.items()},
        mode=mode, batch=opts.get("batch", "auto"), snapshots=snapshots,
        figures=opts.get("figures", False), trend=trend,
    )
    study.points = _make_points(study, base_sets)
    return study


def _combinations(study: Study) -> list[dict[str, Any]]:
    keys = study.keys
    if study.mode == "zip":
        lengths = {len(v) for v in study.sweep.values()}
        if len(lengths) != 1:
            raise ValueError("study.mode = 'zip' needs sweep lists of one length; got "
                             + ", ".join(f"{k}: {len(v)}" for k, v in study.sweep.items()))
        return [dict(zip(keys, vals, strict=True)) for vals in zip(*study.sweep.values(),
                                                                    strict=True)]
    return [dict(zip(keys, vals, strict=True))
            for vals in itertools.product(*study.sweep.values())]


def _make_points(study: Study, base_sets: Sequence[str]) -> list[Point]:
    base_toml = config.case_to_toml(study.base_case)
    fd, tmp = tempfile.mkstemp(suffix=".toml", prefix="study_base_")
    points = []
    try:
        with os.fdopen(fd, "w") as f:
            f.write(base_toml)
        for i, values in enumerate(_combinations(study)):
            label = _label(values)
            pname = f"{i:03d}_{label}"
            sets = [f"{k}={_toml_inline(v)}" for k, v in values.items()]
            desc = (study.base_case["meta"]["description"] + f" | study {study.name}: "
                    + ", ".join(f"{k} = {_toml_inline(v)}" for k, v in values.items()))
            meta = [f"meta.name={study.name}-{pname}", f"meta.description={desc}"]
            try:
                case = config.load_case(tmp, sets + meta)
            except ValueError as err:
                raise ValueError(f"study {study.name!r}, point {i} ({label}): {err}") from None
            points.append(Point(i, pname, values, sets, case))
    finally:
        os.unlink(tmp)
    return points


def load_study(path: str | Path, sets: Sequence[str] = ()) -> Study:
    """Read and validate a study file; `sets` are extra base-case overrides."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"study file {str(path)!r} is not valid TOML: {err}") from None
    except OSError as err:
        raise ValueError(f"study file {str(path)!r} cannot be read: {err.strerror}") from None
    return study_from_dict(raw, base_dir=path.parent, name=path.stem, sets=sets)


def study_to_toml(study: Study) -> str:
    """The study with its base case fully resolved inline (reloads to the same points)."""
    import tomli_w

    raw = {
        "study": {"name": study.name, "description": study.description, "mode": study.mode,
                  "batch": study.batch, "snapshots": study.snapshots, "figures": study.figures,
                  "trend": study.trend},
        "base": study.base_case,
        "sweep": study.sweep,
    }
    return (f"# rocksph_jax study {study.name!r}, resolved (base case from {study.base_source})\n"
            + tomli_w.dumps(raw))


# ---- planning and running ---------------------------------------------------------------------


def _build_all(study: Study, only: Sequence[int] | None) -> dict[int, config.Setup]:
    idx = range(len(study.points)) if only is None else only
    out = {}
    for i in idx:
        p = study.points[i]
        if p.case["numerics"]["dtype"] == "float64":
            import jax

            jax.config.update("jax_enable_x64", True)
        out[i] = config.build(p.case)
    return out


def plan(study: Study, only: Sequence[int] | None = None) -> list[list[int]]:
    """The compile groups of the study's points (indices into study.points)."""
    setups = _build_all(study, only)
    idx = list(setups)
    return [[idx[j] for j in g] for g in batch.group_setups([setups[i] for i in idx])]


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


def _meta(setup: config.Setup, params) -> dict:
    import jax

    from rocksph_jax.pipeline import params_dict

    return {"version": __version__, "jax_version": jax.__version__, "dtype": setup.model.dtype,
            "case": setup.case, "params": params_dict(params)}


def _write_point(out: Path, point: Point, setup: config.Setup, res: batch.MemberResult,
                 figures: bool) -> dict:
    d = out / "runs" / point.name
    d.mkdir(parents=True, exist_ok=True)
    case_toml = config.case_to_toml(point.case)
    (d / "case.toml").write_text(case_toml)
    meta = _meta(setup, res.params)
    restart = runner.restart_arrays(res.state)
    restart["model_neighbour_capacity"] = np.asarray(res.model.neighbour_capacity)
    restart["model_cell_capacity"] = np.asarray(res.model.cell_capacity)
    io.write_run(d / "run.h5", meta, res.curve, res.snapshots, restart)
    io.write_curve_csv(d / "stress_strain.csv", res.curve, meta)
    if figures:
        from rocksph_jax import plotting

        plotting.plot_run(io.read_run(d / "run.h5"), d)
    info = {"n_particles": setup.particles.n, "n_steps": setup.n_steps, "wall_s": res.wall_s,
            "mode": res.mode, "error": res.error, "dt_s": setup.dt_s}
    row = summarise(point, info, res.curve, res.first_failure_steps, res.chunk_stats)
    payload = {"row": row, "info": info, "case_toml": case_toml,
               "chunk_stats": res.chunk_stats, "first_failure_steps": res.first_failure_steps}
    with io.atomic_path(d / "result.json") as tmp:
        tmp.write_text(json.dumps(payload, indent=1, default=float))
    return row


def _done_row(out: Path, point: Point, recompute: bool = False) -> dict | None:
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


@dataclasses.dataclass
class StudyResult:
    study: Study
    out_dir: Path
    rows: list[dict]  # one per point with a result, in point order
    pending: list[str]  # points without a result yet
    files: list[Path]
    wall_s: float


def run_study(
    study: Study,
    out_dir: str | Path,
    *,
    batch_mode: str | None = None,
    progress: bool = True,
    resume: bool = True,
    only: Sequence[int] | None = None,
    finalize: bool = True,
) -> StudyResult:
    """Run the study's points (all, or the indices `only`) and write every output.

    `resume`: skip points whose `result.json` holds a result for the same case. `finalize`:
    write summary.csv/.md and the figures from every point that has a result (cluster jobs
    that each run a share pass False and `collect` once at the end).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with io.atomic_path(out / "study.toml") as tmp:  # jobs of one study may write it at once
        tmp.write_text(study_to_toml(study))
    mode = batch_mode or study.batch
    t0 = time.perf_counter()
    todo = [i for i in (range(len(study.points)) if only is None else only)
            if not (resume and _done_row(out, study.points[i]) is not None)]
    setups = _build_all(study, todo)
    groups = [[todo[j] for j in g] for g in batch.group_setups([setups[i] for i in todo])]
    total = sum(setups[i].n_steps for i in todo)
    bar = runner.Progress(total, f"study {study.name}", progress and total > 0)
    done = [0]

    def tick(n: int) -> None:
        done[0] += n
        bar.update(min(done[0], total), f"({len(groups)} group(s), {len(todo)} run(s))")

    for g in groups:
        def write(j: int, res: batch.MemberResult, g=g) -> None:  # each point as it finishes
            i = g[j]
            _write_point(out, study.points[i], setups[i], res, study.figures)

        batch.run_batch([setups[i] for i in g], mode=mode, snapshots=study.snapshots,
                        on_progress=tick, on_result=write)
    res = collect(study, out) if finalize else _collect_rows(study, out)
    res.wall_s = time.perf_counter() - t0
    return res


def _collect_rows(study: Study, out: Path, recompute: bool = False) -> StudyResult:
    rows, pending = [], []
    for p in study.points:
        r = _done_row(out, p, recompute)
        (rows.append(r) if r is not None else pending.append(p.name))
    return StudyResult(study, out, rows, pending, [], 0.0)


def collect(study: Study, out_dir: str | Path) -> StudyResult:
    """Gather every point's result.json and write summary.csv, summary.md, curves.png and
    trend.png (points still without a result are listed in `pending`)."""
    out = Path(out_dir)
    res = _collect_rows(study, out, recompute=True)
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


# ---- figures ----------------------------------------------------------------------------------


def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path, dpi: int = 110) -> Path:
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return Path(path)


def _key_label(key: str) -> str:
    leaf = key.split(".")[-1]
    for unit, text in (("_mm", " (mm)"), ("_MPa", " (MPa)"), ("_GPa", " (GPa)"),
                       ("_deg", " (deg)"), ("_m_s", " (m/s)")):
        if leaf.endswith(unit):
            return key[: len(key) - len(unit)] + text
    return key


def plot_curves(study: Study, rows, curves: Mapping[str, Mapping[str, np.ndarray]],
                path: str | Path) -> Path:
    """Every point's stress-strain curve overlaid (strain %, stress MPa, compression +)."""
    fig = _figure(6.4, 4.4)
    ax = fig.add_subplot()
    cmap = __import__("matplotlib").colormaps["viridis"]
    n = max(len(rows) - 1, 1)
    for k, r in enumerate(rows):
        c = curves.get(r["point"])
        if c is None:
            continue
        label = ", ".join(f"{kk.split('.')[-1]} {r[kk]}" for kk in study.keys)
        ax.plot(100 * c["axial_strain"], c["axial_stress_MPa"], color=cmap(0.9 * k / n), lw=1.2,
                label=label)
    ax.set_xlabel("axial strain (%, compression +)")
    ax.set_ylabel("axial stress (MPa, compression +)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best", ncol=1 if len(rows) <= 8 else 2)
    ax.set_title(f"study {study.name}", fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(path))


def plot_trend(study: Study, rows, path: str | Path) -> Path:
    """Peak strength and crack initiation stress (left) and pre-peak modulus (right) against
    the trend key; one line per combination of the other sweep keys."""
    x_key = study.trend
    others = [k for k in study.keys if k != x_key]
    xs = [r[x_key] for r in rows]
    numeric = all(isinstance(x, int | float) and not isinstance(x, bool) for x in xs)
    cats = list(dict.fromkeys(str(x) for x in xs))
    xpos = (lambda v: float(v)) if numeric else (lambda v: float(cats.index(str(v))))
    series: dict[tuple, list] = {}
    for r in rows:
        series.setdefault(tuple(r[k] for k in others), []).append(r)
    fig = _figure(9.0, 3.8)
    a1, a2 = fig.subplots(1, 2)
    cmap = __import__("matplotlib").colormaps["tab10"]
    for j, (key, rs) in enumerate(series.items()):
        rs = sorted(rs, key=lambda r: xpos(r[x_key]))
        x = [xpos(r[x_key]) for r in rs]
        lab = ", ".join(f"{k.split('.')[-1]} {v}" for k, v in zip(others, key, strict=True))
        col = cmap(j % 10)
        a1.plot(x, [_num(r["peak_stress_MPa"]) for r in rs], "o-", color=col,
                label=("peak " + lab).strip())
        a1.plot(x, [_num(r["crack_initiation_stress_MPa"]) for r in rs], "x--", color=col,
                label=("crack initiation " + lab).strip())
        a2.plot(x, [_num(r["modulus_GPa"]) for r in rs], "s-", color=col,
                label=("own window " + lab).strip())
        if any(math.isfinite(_num(r.get("modulus_common_GPa"))) for r in rs):
            a2.plot(x, [_num(r.get("modulus_common_GPa")) for r in rs], "^:", color=col,
                    label=("common window " + lab).strip())
    for a in (a1, a2):
        a.set_xlabel(_key_label(x_key))
        a.grid(alpha=0.3)
        if not numeric:
            a.set_xticks(range(len(cats)), cats, rotation=20, fontsize=7)
    a1.set_ylabel("stress (MPa, compression +)")
    a1.set_ylim(bottom=0)
    a2.set_ylabel("pre-peak modulus (GPa)")
    mods = [_num(r.get(k)) for r in rows for k in ("modulus_GPa", "modulus_common_GPa")]
    mods = [m for m in mods if math.isfinite(m)]
    if mods:  # at least +-5 % around the mean: round-off spread is not drawn as a trend
        mid, half = 0.5 * (max(mods) + min(mods)), 0.5 * (max(mods) - min(mods))
        half = max(half * 1.15, 0.05 * mid)
        a2.set_ylim(mid - half, mid + half)
    a1.legend(fontsize=7, loc="best")
    a2.legend(fontsize=7, loc="best")
    a1.set_title(f"study {study.name}: strength", fontsize=10)
    a2.set_title("stiffness", fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(path))


def plot_damage_maps(study: Study, rows, out_dir: str | Path, path: str | Path) -> Path | None:
    """The final particles of every point coloured by failure mechanism (intact grey, tensile
    red, shear blue), one panel per point: for a two-key grid, rows = first key, columns =
    second key (the layout of the paper's Tables 4-7); else one row (wrapping after 6)."""
    from rocksph_jax.plotting import INTACT_RGB, SHEAR_RGB, TENSILE_RGB

    out_dir = Path(out_dir)
    snaps = {}
    for r in rows:
        f = out_dir / "runs" / r["point"] / "run.h5"
        if f.is_file():
            run = io.read_run(f)
            if run["snapshots"]:
                snaps[r["point"]] = (run["snapshots"][-1], run["meta"]["case"])
    if not snaps:
        return None
    keys = study.keys
    if study.mode == "grid" and len(keys) == 2:
        k0, k1 = keys
        v0, v1 = study.sweep[k0], study.sweep[k1]
        place = {r["point"]: (v0.index(r[k0]) if r[k0] in v0 else 0,
                              v1.index(r[k1]) if r[k1] in v1 else 0) for r in rows}
        nr, nc = len(v0), len(v1)
    else:
        nc = min(len(rows), 6)
        nr = math.ceil(len(rows) / nc)
        place = {r["point"]: divmod(i, nc) for i, r in enumerate(rows)}
    case0 = next(iter(snaps.values()))[1]
    w, h = case0["specimen"]["width_mm"], case0["specimen"]["height_mm"]
    pw = 1.9
    fig = _figure(pw * nc + 0.4, pw * h / w * nr + 0.6 * nr + 0.3)
    axes = np.atleast_2d(fig.subplots(nr, nc, squeeze=False))
    for ax in axes.ravel():
        ax.set_axis_off()
    colours = np.array([INTACT_RGB, TENSILE_RGB, SHEAR_RGB])
    for r in rows:
        if r["point"] not in snaps:
            continue
        snap, case = snaps[r["point"]]
        i, j = place[r["point"]]
        ax = axes[i, j]
        xy = np.asarray(snap["positions"]) * 1e3
        mode = np.clip(np.asarray(snap["fail_mode"]).astype(int), 0, 2)
        dx = case["specimen"]["dx_mm"]
        in_per_mm = pw * 0.9 / w
        ax.scatter(xy[:, 0], xy[:, 1], c=colours[mode], marker="s", lw=0,
                   s=(1.05 * dx * in_per_mm * 72) ** 2)
        ax.set_xlim(-0.1 * w, 1.1 * w)
        ax.set_ylim(-0.05 * h, 1.05 * h)
        ax.set_aspect("equal")
        title = "\n".join(f"{k.split('.')[-1]} {_label_value(r[k])}" for k in keys)
        ax.set_title(title + f"\npeak {_num(r['peak_stress_MPa']):.1f} MPa", fontsize=7)
    fig.suptitle(f"study {study.name}: final state (grey intact, red tensile, blue shear)",
                 fontsize=8)
    fig.tight_layout()
    return _save(fig, Path(path), dpi=100)


# ---- command line -----------------------------------------------------------------------------


def _parse_points(text: str | None, n: int) -> list[int] | None:
    if not text:
        return None
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        try:
            lo, hi = int(a), int(b or a)
        except ValueError:
            raise ValueError(f"--points {text!r}: expected indices like 0,2,5-7") from None
        if not (0 <= lo <= hi < n):
            raise ValueError(f"--points {text!r}: allowed indices 0..{n - 1}")
        out.extend(range(lo, hi + 1))
    return sorted(set(out))


def _cmd_study(args) -> int:
    study = load_study(args.study, args.set or [])
    out = Path(args.out or f"runs/studies/{study.name}")
    only = _parse_points(args.points, len(study.points))
    if args.group is not None:
        groups = plan(study, only)
        if not 0 <= args.group < len(groups):
            raise ValueError(f"--group {args.group}: allowed 0..{len(groups) - 1} (see --list)")
        only = groups[args.group]
    if args.list:
        groups = plan(study, only)
        setups = _build_all(study, only)
        mode = batch.resolve_mode(args.batch or study.batch)
        print(f"study '{study.name}': {len(study.points)} point(s), {len(groups)} compile "
              f"group(s), batch mode {mode}; base case from {study.base_source}")
        for gi, g in enumerate(groups):
            for i in g:
                s = setups[i]
                print(f"  group {gi}  [{i}] {study.points[i].name}: {s.particles.n} particles, "
                      f"{s.n_steps} steps  ({' '.join(study.points[i].sets)})")
        return 0
    if args.collect:
        res = collect(study, out)
    else:
        res = run_study(study, out, batch_mode=args.batch, progress=not args.quiet,
                        resume=not args.fresh, only=only)
    for r in res.rows:
        vals = ", ".join(f"{k.split('.')[-1]} {r[k]}" for k in study.keys)
        print(f"{r['point']}: peak {_num(r['peak_stress_MPa']):.2f} MPa at strain "
              f"{_num(r['peak_strain']):.5f}, modulus {_num(r['modulus_GPa']):.3f} GPa, crack "
              f"initiation {_num(r['crack_initiation_stress_MPa']):.2f} MPa  [{vals}; "
              f"{r['status']}]")
    if res.pending:
        print(f"{len(res.pending)} point(s) without a result yet: " + ", ".join(res.pending))
    if res.files:
        print(f"outputs in {out}/: " + ", ".join(p.name for p in res.files) + ", runs/")
    return 0


def add_parser(sub) -> None:
    """Add `rocksph study` to the CLI's subparsers (called by rocksph_jax.cli)."""
    p = sub.add_parser(
        "study",
        help="run a parametric study (sweep over case keys); summary CSV, curves, trend plot",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  rocksph study examples/studies/flaw_length.toml --out runs/fl\n"
               "  rocksph study examples/studies/friction.toml --list\n"
               "  rocksph study examples/studies/cohesion.toml --set specimen.dx_mm=1",
    )
    p.add_argument("study", help="study TOML file ([study], [base] or study.base, [sweep])")
    p.add_argument("--out", help="output folder (default runs/studies/<study name>)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a key of the base case (repeatable), e.g. specimen.dx_mm=1")
    p.add_argument("--batch", choices=("auto", "vmap", "loop"),
                   help="how points sharing a layout run (default: the study's, else auto)")
    p.add_argument("--points", help="run only these point indices, e.g. 0,2,4-6")
    p.add_argument("--group", type=int,
                   help="run only compile group N (see --list; one SLURM array task per group)")
    p.add_argument("--list", action="store_true", help="print the points and groups, run nothing")
    p.add_argument("--collect", action="store_true",
                   help="only gather the results already in --out into the summary and figures")
    p.add_argument("--fresh", action="store_true", help="rerun points that already have results")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_study)


if __name__ == "__main__":  # pragma: no cover
    from rocksph_jax.cli import main

    sys.exit(main(["study", *sys.argv[1:]]))
