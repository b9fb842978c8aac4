"""Curves as CSV: the run's stress-strain file (`stress_strain.csv`) and measured lab curves.

numpy only. Signs at this boundary: axial strain, axial stress and platen forces are
*compression positive*; `lateral_strain` uses the same convention, so a specimen that gets wider
has negative lateral strain (elastic plane strain: lateral/axial = -nu/(1 - nu)).

* **curve**: dict of equal-length 1D arrays with exactly the keys of `CURVE_COLUMNS`.
* **meta**: dict with `version`, `jax_version`, `dtype`, `case` and `params` (name -> float,
  SI; the unit is read from the name's suffix, `param_unit`).
"""

from __future__ import annotations

import math
import os
import re
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from rocksph_jax.io.files import atomic_path

__all__ = [
    "CURVE_COLUMNS", "CURVE_UNITS", "META_KEYS", "param_unit", "validate_curve", "validate_meta",
    "write_curve_csv", "read_curve_csv", "read_experimental_curve",
]

MAX_CURVE_STRAIN = 1.0  # a measured axial strain (fraction) above this is a unit slip
MAX_CURVE_STRESS_MPA = 5000.0  # no rock carries 5 GPa in uniaxial compression: Pa or kPa

CURVE_COLUMNS: tuple[str, ...] = (
    "axial_strain", "axial_stress_MPa", "lateral_strain", "time_s",
    "top_force_N_per_m", "bottom_force_N_per_m", "kinetic_energy", "external_work",
    "tensile_failed", "shear_failed",
)
# Columns that run files written before they existed lack (read back as NaN: unknown).
LATER_COLUMNS: tuple[str, ...] = ("tensile_failed", "shear_failed")
CURVE_UNITS: dict[str, str] = {
    "axial_strain": "1 (fraction; platen displacement / initial height; compression positive)",
    "axial_stress_MPa": "MPa (top platen reaction / specimen width; compression positive)",
    "lateral_strain": "1 (fraction; compression positive, so widening is negative)",
    "time_s": "s",
    "top_force_N_per_m": "N/m (per metre thickness; compression positive)",
    "bottom_force_N_per_m": "N/m (per metre thickness; compression positive)",
    "kinetic_energy": "J/m (per metre thickness)",
    "external_work": "J/m (work done by the platens, per metre thickness)",
    "tensile_failed": "count (particles that failed in tension first; crack initiation = the "
                      "first nonzero row)",
    "shear_failed": "count (particles that failed in shear first)",
}
META_KEYS = ("version", "jax_version", "dtype", "case", "params")
# Units of the Params fields that the suffix rule cannot tell (e.g. `weibull_m` is not metres).
_KNOWN_UNITS = {"weibull_log10_k": "log10(m^-3)", "weibull_m": "1", "softening_threshold": "1"}
_UNIT_SUFFIXES = (
    ("_kg_m3", "kg/m^3"), ("_m_s", "m/s"), ("_j_m", "J/m"), ("_pa", "Pa"), ("_rad", "rad"),
    ("_mm", "mm"), ("_s", "s"),
)


def param_unit(name: str) -> str:
    """SI unit of a parameter from its name's suffix (`cohesion_pa` -> 'Pa'); '1' if none."""
    if name in _KNOWN_UNITS:
        return _KNOWN_UNITS[name]
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return "1"


def _param_lines(params: Mapping[str, Any]) -> list[str]:
    lines = []
    for name, value in params.items():
        v = float(value)
        unit = param_unit(name)
        extra = ""
        if unit == "Pa":
            extra = f"  ({v / 1e6:.6g} MPa)"
        elif unit == "rad":
            extra = f"  ({math.degrees(v):.6g} deg)"
        lines.append(f"{name} = {v!r} {unit}{extra}")
    return lines


def validate_curve(curve: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Check the curve contract; return float64 copies in `CURVE_COLUMNS` order. A curve of the
    earlier contract (without any of `LATER_COLUMNS`) gets them as NaN (not recorded)."""
    if not any(c in curve for c in LATER_COLUMNS) and CURVE_COLUMNS[0] in curve:
        n_rows = len(np.atleast_1d(curve[CURVE_COLUMNS[0]]))  # a curve of the earlier contract
        curve = {**curve, **{c: np.full(n_rows, np.nan) for c in LATER_COLUMNS}}
    missing = [c for c in CURVE_COLUMNS if c not in curve]
    unknown = sorted(set(curve) - set(CURVE_COLUMNS))
    if missing or unknown:
        raise ValueError(
            f"curve keys: missing {missing}, unknown {unknown}; "
            f"allowed exactly {list(CURVE_COLUMNS)}"
        )
    out = {c: np.asarray(curve[c], dtype=np.float64) for c in CURVE_COLUMNS}
    n = len(out[CURVE_COLUMNS[0]]) if out[CURVE_COLUMNS[0]].ndim == 1 else -1
    for c, a in out.items():
        if a.ndim != 1 or len(a) != n:
            raise ValueError(
                f"curve['{c}'] has shape {a.shape}; all curve columns must be 1D of length "
                f"{n} (the length of '{CURVE_COLUMNS[0]}')"
            )
    return out


def validate_meta(meta: Mapping[str, Any]) -> None:
    """Check that meta has the required keys and float-convertible params."""
    missing = [k for k in META_KEYS if k not in meta]
    if missing:
        raise ValueError(f"meta: missing key(s) {missing}; required {list(META_KEYS)}")
    if not isinstance(meta["case"], Mapping):
        raise ValueError(
            f"meta['case'] must be a dict (the resolved TOML), got {type(meta['case']).__name__}"
        )
    for name, value in meta["params"].items():
        try:
            float(value)
        except (TypeError, ValueError):
            raise ValueError(f"meta['params']['{name}'] = {value!r} is not a number") from None



def write_curve_csv(
    path: str | os.PathLike, curve: Mapping[str, Any], meta: Mapping[str, Any]
) -> Path:
    """Write `stress_strain.csv`: a '#' header (units, signs, provenance, parameters), one line of
    column names, then one row per recorded sample (shortest round-trip float repr)."""
    data = validate_curve(curve)
    validate_meta(meta)
    path = Path(path)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as f:
        f.write("# rocksph_jax stress-strain curve: 2D plane-strain uniaxial compression\n")
        f.write("# sign convention: compression positive (axial and lateral strain, stress,"
                " platen forces); widening gives negative lateral_strain\n")
        f.write("# columns (unit):\n")
        for c in CURVE_COLUMNS:
            f.write(f"#   {c}: {CURVE_UNITS[c]}\n")
        for key in ("version", "jax_version", "dtype"):
            f.write(f"# {key}: {meta[key]}\n")
        f.write("# parameters (SI):\n")
        for line in _param_lines(meta["params"]):
            f.write(f"#   {line}\n")
        f.write(",".join(CURVE_COLUMNS) + "\n")
        cols = [data[c] for c in CURVE_COLUMNS]
        for row in zip(*cols, strict=True):
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    return path


def read_curve_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a `stress_strain.csv` written by `write_curve_csv` (skips '#' lines)."""
    path = Path(path)
    lines = [ln for ln in path.read_text(encoding="utf-8").splitlines()
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{path}: no column-name line; expected {','.join(CURVE_COLUMNS)}")
    names = [s.strip() for s in lines[0].split(",")]
    if sorted(names) != sorted(CURVE_COLUMNS):
        raise ValueError(f"{path}: columns {names}; expected {list(CURVE_COLUMNS)}")
    rows = []
    for i, ln in enumerate(lines[1:], start=2):
        fields = ln.split(",")
        if len(fields) != len(names):
            raise ValueError(
                f"{path}: data line {i} has {len(fields)} fields, expected {len(names)}"
            )
        rows.append([float(s) for s in fields])
    arr = np.array(rows, dtype=np.float64).reshape(len(rows), len(names))
    return {c: arr[:, names.index(c)].copy() for c in CURVE_COLUMNS}



_NUM = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$", re.I)


def _split(line: str) -> list[str]:
    if ";" in line:  # semicolon CSV, possibly with decimal commas (European locales)
        return [s.strip().replace(",", ".") for s in line.split(";")]
    if "," in line:
        return [s.strip() for s in line.split(",")]
    return line.split()


def read_experimental_curve(
    path: str | os.PathLike, strain_unit: Literal["fraction", "percent"] = "fraction"
) -> tuple[np.ndarray, np.ndarray]:
    """Read a measured curve: columns `axial_strain, axial_stress_MPa`, compression positive.

    Accepts comma, semicolon (decimal commas allowed) or whitespace separators, '#' comments,
    an optional header line (named columns are picked by name; any other header such as
    WebPlotDigitizer's 'X,Y' means strain then stress) and header-less two-column exports.
    `strain_unit` declares the strain column: 'fraction' or 'percent' (divided by 100).
    Returns (axial_strain as a fraction, axial_stress in MPa), float64, in file order.
    Raises ValueError naming the file, line and column for: a missing file, a directory, a
    binary file, no data, fewer than 3 rows, a missing column, a non-number, NaN/inf,
    decreasing strain, negative strain or stress, strain above 1 (as a fraction) or stress above
    5000 MPa (a unit slip).
    """
    if strain_unit not in ("fraction", "percent"):
        raise ValueError(
            f"strain_unit = {strain_unit!r} is out of range: allowed 'fraction' or 'percent'"
        )
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path}: curve file not found (allowed: a CSV of axial_strain, "
                         "axial_stress_MPa)")
    if path.is_dir():
        raise ValueError(f"{path}: is a directory; allowed: a curve CSV file")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not a text CSV (not UTF-8 at byte {err.start}); allowed: a "
                         "CSV of axial_strain, axial_stress_MPa") from None
    rows = [(i, _split(ln)) for i, ln in enumerate(text.splitlines(), start=1)
            if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise ValueError(f"{path}: no data rows (empty file or only comments)")
    cols, named = (0, 1), False
    first_line, first = rows[0]
    numeric = [bool(_NUM.match(s)) for s in first]
    if any(numeric) and not all(numeric):
        c = numeric.index(False)
        label = ("axial_strain", "axial_stress_MPa")[c] if c < 2 else f"column {c + 1}"
        raise ValueError(f"{path}: line {first_line}, column '{label}': cannot read "
                         f"{first[c]!r} as a number")
    if not any(numeric):
        names = [s.strip().strip('"').lower() for s in first]
        if "axial_strain" in names and "axial_stress_mpa" in names:
            cols = (names.index("axial_strain"), names.index("axial_stress_mpa"))
            named = True
        elif len(first) != 2:
            raise ValueError(f"{path}: header line {first_line} has {len(first)} columns {first};"
                             " name them axial_strain, axial_stress_MPa or give exactly 2")
        rows = rows[1:]
    if len(rows) < 3:
        raise ValueError(f"{path}: {len(rows)} data row(s); at least 3 are needed")
    labels = ("axial_strain", "axial_stress_MPa")
    values = np.empty((len(rows), 2))
    for r, (line_no, fields) in enumerate(rows):
        if len(fields) < 2:
            raise ValueError(f"{path}: line {line_no} has {len(fields)} column(s); expected 2 "
                             "(axial_strain, axial_stress_MPa)")
        if not named and len(fields) > 2:
            raise ValueError(f"{path}: line {line_no} has {len(fields)} columns; expected 2, or a "
                             "header naming axial_strain and axial_stress_MPa")
        for k, (c, label) in enumerate(zip(cols, labels, strict=True)):
            s = fields[c] if c < len(fields) else ""
            if not _NUM.match(s):
                raise ValueError(f"{path}: line {line_no}, column '{label}': cannot read {s!r} "
                                 "as a number")
            v = float(s)
            if not math.isfinite(v):
                raise ValueError(f"{path}: line {line_no}, column '{label}': {s!r} is not finite")
            values[r, k] = v
    strain, stress = values[:, 0], values[:, 1]
    if strain_unit == "percent":
        strain = strain / 100.0
    for r in range(1, len(rows)):
        if strain[r] < strain[r - 1]:
            now, prev = float(values[r, 0]), float(values[r - 1, 0])
            raise ValueError(f"{path}: non-monotone strain at line {rows[r][0]} (column "
                             f"'axial_strain' {now!r} < previous {prev!r}); strain must be "
                             "non-decreasing (sort or clean the digitised points)")
    for k, arr in ((0, strain), (1, stress)):
        if (arr < 0).any():
            r = int(np.argmax(arr < 0))
            raise ValueError(f"{path}: line {rows[r][0]}, column '{labels[k]}' = "
                             f"{float(values[r, k])!r} is negative; curves are compression "
                             "positive (flip the sign)")
    for k, arr, hi, hint in ((0, strain, MAX_CURVE_STRAIN, "a fraction; percent values need "
                              "strain_unit='percent' (--strain-unit percent)"),
                             (1, stress, MAX_CURVE_STRESS_MPA, "MPa; is it in kPa or Pa?")):
        if (arr > hi).any():
            r = int(np.argmax(arr > hi))
            raise ValueError(f"{path}: line {rows[r][0]}, column '{labels[k]}' = "
                             f"{float(values[r, k])!r} is out of range: allowed [0, {hi:g}] "
                             f"({hint})")
    if strain_unit == "fraction" and strain.max() > 0.1:
        warnings.warn(f"{path}: max axial strain {strain.max():.3g} as a fraction is "
                      f"{100 * strain.max():.3g} %; did you mean strain_unit='percent'?",
                      stacklevel=2)
    return strain.copy(), stress.copy()
