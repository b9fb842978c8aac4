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
    batch = "auto"                             # "auto" | "vmap" | "loop" (rocksph_jax.run.batch)
    snapshots = 4                              # particle snapshots kept per run (+ the last)
    figures = false                            # per-run figures (rocksph plot RUN.h5 redraws)
    trend = "flaws.0.length_mm"                # x axis of the trend plot (default: first key)

    [sweep]                                    # key (as in --set) -> list of values
    "flaws.0.length_mm" = [10.0, 14.0, 20.0, 26.0]

Sweep keys are the `--set` paths of `rocksph_jax.case.config` (`section.key`, `flaws.N.key`, or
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

import dataclasses
import itertools
import json
import math
import os
import re
import tempfile
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rocksph_jax.case import config
from rocksph_jax.run import batch

__all__ = ["Point", "Study", "load_study", "study_from_dict", "study_to_toml", "SUMMARY_COLUMNS",
           "SEED_KEY", "with_seeds", "check_seed_sweep"]

SEED_KEY = "material.seed"  # a sweep over it is a seed ensemble (studies/ensemble.py)

_STUDY_KEYS = {
    "name": str, "description": str, "base": str, "set": list, "mode": str, "batch": str,
    "snapshots": int, "figures": bool, "trend": str,
}
SUMMARY_COLUMNS = (
    "peak_stress_MPa", "peak_strain", "modulus_GPa", "crack_initiation_stress_MPa",
    "crack_initiation_strain", "crack_initiation_window_MPa", "final_stress_MPa",
    "stress_drop_fraction", "modulus_common_GPa", "n_tensile", "n_shear", "friction_inward",
    "friction_opposes_slip",
    "contact_outward_mm", "friction_mobilised", "max_ke_over_work_pre_peak",
    # the UCS-report numbers of summary.json (report.metrics.lab_summary)
    "tangent_modulus_50_GPa", "secant_modulus_50_GPa", "poisson_ratio_50", "crack_damage_MPa",
    "residual_strength_MPa", "post_peak_modulus_GPa", "n_particles",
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
    check_seed_sweep(study)
    return study


def with_seeds(raw: Mapping[str, Any], n_seeds: int, case_path: str) -> dict[str, Any]:
    """The study contents with `material.seed = [0 .. n_seeds-1]` in the sweep (the last key:
    in grid mode every combination of the other keys runs every seed). A file without [study]
    and [sweep] is a case file: the result is a seed study with it as the base."""
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 2:
        raise ValueError(f"--seeds {n_seeds!r} is out of range: allowed an integer >= 2")
    raw = dict(raw)
    if "study" not in raw and "sweep" not in raw:  # a case file
        raw = {"study": {"base": str(Path(case_path).resolve()), "trend": SEED_KEY}}
    sweep = {k: v for k, v in dict(raw.get("sweep", {})).items() if k != SEED_KEY}
    sweep[SEED_KEY] = list(range(n_seeds))
    raw["sweep"] = sweep
    return raw


def check_seed_sweep(study: Study) -> None:
    """A seed sweep needs heterogeneous rock: the seed moves nothing else."""
    if SEED_KEY not in study.sweep:
        return
    for p in study.points:
        if p.case["material"]["heterogeneity"] != "weibull":
            raise ValueError(
                f"study {study.name!r}, point {p.index}: sweep over material.seed with "
                "material.heterogeneity = 'none' (every seed gives the same run): allowed with "
                "heterogeneity 'weibull' (--set material.heterogeneity=\"weibull\")")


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


def load_study(path: str | Path, sets: Sequence[str] = (), seeds: int | None = None) -> Study:
    """Read and validate a study file; `sets` are extra base-case overrides; `seeds` = N adds
    the sweep material.seed = [0 .. N-1] (`with_seeds`; a case file becomes a seed study)."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"study file {str(path)!r} is not valid TOML: {err}") from None
    except OSError as err:
        raise ValueError(f"study file {str(path)!r} cannot be read: {err.strerror}") from None
    name = path.stem
    if seeds is not None:
        if "study" not in raw and "sweep" not in raw:
            name = f"{path.stem}_seeds"
        raw = with_seeds(raw, seeds, str(path))
    return study_from_dict(raw, base_dir=path.parent, name=name, sets=sets)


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
