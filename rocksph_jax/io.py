"""Host-side input/output: stress-strain CSV, one HDF5 file per run, legacy VTK, lab curves.

numpy/h5py only (no jax). Every file is written atomically: into a temporary file in the target
directory, then `os.replace`d over the target, so a crash or an exception never leaves a
half-written file and never damages the previous version.

Contract with the solver (the data handed in; units SI unless the name says otherwise)

* **curve**: dict of equal-length 1D arrays with exactly the keys of `CURVE_COLUMNS`.
  Rock-mechanics signs at this boundary: axial strain, axial stress and platen forces are
  *compression positive*; `lateral_strain` uses the same compression-positive convention, so a
  specimen that gets wider has negative lateral strain (elastic plane strain:
  lateral/axial = -nu/(1 - nu) = -0.247 for the default rock).
* **snapshot**: dict with `step` (int), `time_s` (s), `positions` (N, 2) m, `displacement`
  (N, 2) m, `stress` (N, 4) Pa *tension positive*, columns xx, yy, xy, zz, `damage` (N,) in
  [0, 1], `plastic_strain` (N,), `fail_mode` (N,) int: 0 intact, 1 tensile first, 2 shear first.
* **meta**: dict with `version`, `jax_version`, `dtype` (str), `case` (the resolved case as the
  nested dict of its TOML; TOML has no null, so keys whose value is None are left out of the
  stored text) and `params` (name -> float, SI; the unit is read from the name's suffix).

HDF5 layout (`write_run` / `read_run`): /config (attr `case_toml` + the case as nested groups
and attributes), /params (scalar datasets with a `unit` attr), /curve (1D datasets), /snapshots/
NNNNNN (index in save order; attrs `step`, `time_s`), /restart (flat solver-state arrays, exact
dtypes), /provenance (attrs), and /VTKHDF: the last snapshot as a VTKHDF 1.0 UnstructuredGrid of
vertex cells, so ParaView's VTKHDF reader can open the run file directly. `export_vtk` writes
every snapshot as legacy ASCII .vtk POLYDATA plus a `.vtk.series` file for ParaView.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import math
import os
import platform
import re
import shutil
import socket
import tempfile
import tomllib
import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import h5py
import numpy as np

__all__ = [
    "CURVE_COLUMNS", "CURVE_UNITS", "SNAPSHOT_ARRAYS", "FORMAT_NAME", "FORMAT_VERSION",
    "atomic_path", "param_unit", "validate_curve", "validate_snapshot", "validate_meta",
    "write_curve_csv", "read_curve_csv", "write_run", "update_run", "append_snapshot",
    "read_run", "read_run_case", "export_vtk", "read_experimental_curve",
]

MAX_CURVE_STRAIN = 1.0  # a measured axial strain (fraction) above this is a unit slip
MAX_CURVE_STRESS_MPA = 5000.0  # no rock carries 5 GPa in uniaxial compression: Pa or kPa
FORMAT_NAME = "rocksph_jax run"
FORMAT_VERSION = 1

CURVE_COLUMNS: tuple[str, ...] = (
    "axial_strain", "axial_stress_MPa", "lateral_strain", "time_s",
    "top_force_N_per_m", "bottom_force_N_per_m", "kinetic_energy", "external_work",
)
CURVE_UNITS: dict[str, str] = {
    "axial_strain": "1 (fraction; platen displacement / initial height; compression positive)",
    "axial_stress_MPa": "MPa (top platen reaction / specimen width; compression positive)",
    "lateral_strain": "1 (fraction; compression positive, so widening is negative)",
    "time_s": "s",
    "top_force_N_per_m": "N/m (per metre thickness; compression positive)",
    "bottom_force_N_per_m": "N/m (per metre thickness; compression positive)",
    "kinetic_energy": "J/m (per metre thickness)",
    "external_work": "J/m (work done by the platens, per metre thickness)",
}
# name -> (trailing shape, unit, integer?)
SNAPSHOT_ARRAYS: dict[str, tuple[tuple[int, ...], str, bool]] = {
    "positions": ((2,), "m", False),
    "displacement": ((2,), "m", False),
    "stress": ((4,), "Pa, tension positive, columns xx, yy, xy, zz", False),
    "damage": ((), "1, in [0, 1]", False),
    "plastic_strain": ((), "1", False),
    "fail_mode": ((), "0 intact, 1 tensile first, 2 shear first", True),
}
_META_KEYS = ("version", "jax_version", "dtype", "case", "params")
# Units of the Params fields that the suffix rule cannot tell (e.g. `weibull_m` is not metres).
_KNOWN_UNITS = {"weibull_log10_k": "log10(m^-3)", "weibull_m": "1", "softening_threshold": "1"}
_UNIT_SUFFIXES = (
    ("_kg_m3", "kg/m^3"), ("_m_s", "m/s"), ("_j_m", "J/m"), ("_pa", "Pa"), ("_rad", "rad"),
    ("_mm", "mm"), ("_s", "s"),
)


# ----------------------------------------------------------------------------- helpers
@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to `path`; on success `os.replace` it onto `path`.

    On any exception the temporary file is removed and an existing `path` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file normal permissions
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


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
    """Check the curve contract; return float64 copies in `CURVE_COLUMNS` order."""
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


def validate_snapshot(snap: Mapping[str, Any], index: int = 0) -> dict[str, Any]:
    """Check the snapshot contract (keys, shapes, fail_mode values); return numpy copies."""
    need = ("step", "time_s", *SNAPSHOT_ARRAYS)
    missing = [k for k in need if k not in snap]
    if missing:
        raise ValueError(f"snapshot {index}: missing key(s) {missing}; required {list(need)}")
    out: dict[str, Any] = {"step": int(snap["step"]), "time_s": float(snap["time_s"])}
    n = np.shape(snap["positions"])[0] if np.ndim(snap["positions"]) >= 1 else -1
    for name, (trail, _unit, is_int) in SNAPSHOT_ARRAYS.items():
        a = np.asarray(snap[name])
        if a.shape != (n, *trail):
            raise ValueError(
                f"snapshot {index}: '{name}' has shape {a.shape}, expected {(n, *trail)} "
                f"(N = {n} particles from 'positions')"
            )
        if is_int:
            if not np.issubdtype(a.dtype, np.integer):
                raise ValueError(f"snapshot {index}: '{name}' must be integer, got {a.dtype}")
            bad = ~np.isin(a, (0, 1, 2))
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(
                    f"snapshot {index}: fail_mode[{i}] = {a[i]} is out of range: allowed 0, 1, 2"
                )
            a = a.astype(np.int8)
        out[name] = a
    return out


def validate_meta(meta: Mapping[str, Any]) -> None:
    """Check that meta has the required keys and float-convertible params."""
    missing = [k for k in _META_KEYS if k not in meta]
    if missing:
        raise ValueError(f"meta: missing key(s) {missing}; required {list(_META_KEYS)}")
    if not isinstance(meta["case"], Mapping):
        raise ValueError(
            f"meta['case'] must be a dict (the resolved TOML), got {type(meta['case']).__name__}"
        )
    for name, value in meta["params"].items():
        try:
            float(value)
        except (TypeError, ValueError):
            raise ValueError(f"meta['params']['{name}'] = {value!r} is not a number") from None


def _provenance(meta: Mapping[str, Any]) -> dict[str, str]:
    return {
        "version": str(meta["version"]), "jax_version": str(meta["jax_version"]),
        "dtype": str(meta["dtype"]),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "host": socket.gethostname(), "python": platform.python_version(),
        "numpy": np.__version__, "h5py": h5py.__version__,
    }


# ----------------------------------------------------------------------------- CSV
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


# ----------------------------------------------------------------------------- HDF5
def _toml_ready(obj: Any) -> Any:
    """numpy -> python, Path -> str, None values dropped (TOML has no null)."""
    if isinstance(obj, Mapping):
        return {str(k): _toml_ready(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list | tuple):
        return [_toml_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _toml_ready(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _write_attrs_tree(group: h5py.Group, tree: Mapping[str, Any]) -> None:
    """Mirror a nested dict as groups and attributes (lists of tables -> numbered groups)."""
    for key, value in tree.items():
        if isinstance(value, Mapping):
            _write_attrs_tree(group.create_group(key), value)
        elif isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
            sub = group.create_group(key)
            for i, v in enumerate(value):
                _write_attrs_tree(sub.create_group(f"{i:04d}"), v)
        elif isinstance(value, list) and value and any(isinstance(v, str) for v in value):
            group.attrs[key] = json.dumps(value)
        else:
            if isinstance(value, datetime.date | datetime.time):
                value = value.isoformat()
            try:
                group.attrs[key] = value
            except (TypeError, ValueError):  # ragged lists and the like: keep them readable
                group.attrs[key] = json.dumps(value, default=str)


def _write_vtkhdf(f: h5py.File, snap: Mapping[str, Any]) -> None:
    """Last snapshot as a VTKHDF 1.0 UnstructuredGrid of vertex cells (ParaView reader)."""
    if "VTKHDF" in f:
        del f["VTKHDF"]
    g = f.create_group("VTKHDF")
    g.attrs["Version"] = np.array([1, 0], dtype=np.int64)
    t = b"UnstructuredGrid"
    g.attrs.create("Type", t, dtype=h5py.string_dtype("ascii", len(t)))
    pos = np.asarray(snap["positions"], dtype=np.float64)
    n = len(pos)
    g["NumberOfPoints"] = np.array([n], dtype=np.int64)
    g["NumberOfCells"] = np.array([n], dtype=np.int64)
    g["NumberOfConnectivityIds"] = np.array([n], dtype=np.int64)
    g["Points"] = np.column_stack([pos, np.zeros(n)])
    g["Connectivity"] = np.arange(n, dtype=np.int64)
    g["Offsets"] = np.arange(n + 1, dtype=np.int64)
    g["Types"] = np.ones(n, dtype=np.uint8)  # VTK_VERTEX
    pd = g.create_group("PointData")
    for name, arr in _vtk_point_arrays(snap).items():
        pd[name] = arr
    fd = g.create_group("FieldData")
    fd["TimeValue"] = np.array([float(snap["time_s"])])
    fd["Step"] = np.array([int(snap["step"])], dtype=np.int64)


def _write_snapshot(group: h5py.Group, index: int, snap: Mapping[str, Any]) -> None:
    g = group.create_group(f"{index:06d}")
    g.attrs["step"] = int(snap["step"])
    g.attrs["time_s"] = float(snap["time_s"])
    for name, (_trail, unit, _is_int) in SNAPSHOT_ARRAYS.items():
        a = np.asarray(snap[name])
        ds = g.create_dataset(name, data=a, compression="gzip" if a.size > 4096 else None)
        ds.attrs["unit"] = unit


def _write_restart(f: h5py.File, restart: Mapping[str, Any] | None) -> None:
    if "restart" in f:
        del f["restart"]
    if restart is None:
        return
    g = f.create_group("restart")
    for name, value in restart.items():
        if "/" in name or not name:
            raise ValueError(f"restart key {name!r}: flat, non-empty names only (no '/')")
        g.create_dataset(name, data=np.asarray(value))  # exact dtype, no lossy filters


def _write_curve(f: h5py.File, data: Mapping[str, np.ndarray]) -> None:
    if "curve" in f:
        del f["curve"]
    g = f.create_group("curve")
    for c in CURVE_COLUMNS:
        g.create_dataset(c, data=data[c]).attrs["unit"] = CURVE_UNITS[c]


def write_run(
    path: str | os.PathLike,
    meta: Mapping[str, Any],
    curve: Mapping[str, Any],
    snapshots: Sequence[Mapping[str, Any]] = (),
    restart: Mapping[str, Any] | None = None,
) -> Path:
    """Write the whole run file atomically (see the module docstring for the layout)."""
    validate_meta(meta)
    data = validate_curve(curve)
    snaps = [validate_snapshot(s, i) for i, s in enumerate(snapshots)]
    import tomli_w  # deferred: only the writer needs it

    path = Path(path)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = FORMAT_VERSION
        _write_curve(f, data)
        gp = f.create_group("params")
        for name, value in meta["params"].items():
            gp.create_dataset(name, data=float(value)).attrs["unit"] = param_unit(name)
        case = _toml_ready(meta["case"])
        gc = f.create_group("config")
        gc.attrs["case_toml"] = tomli_w.dumps(case)
        _write_attrs_tree(gc, case)
        gs = f.create_group("snapshots")
        for i, s in enumerate(snaps):
            _write_snapshot(gs, i, s)
        _write_restart(f, restart)
        f.create_group("provenance").attrs.update(_provenance(meta))
        if snaps:
            _write_vtkhdf(f, snaps[-1])
    return path


def update_run(
    path: str | os.PathLike,
    *,
    curve: Mapping[str, Any] | None = None,
    snapshots: Sequence[Mapping[str, Any]] = (),
    restart: Mapping[str, Any] | None = None,
) -> Path:
    """Atomically update a run file: replace /curve and /restart if given, append snapshots.

    Copies the file to a temporary one, edits the copy, then renames it over the original.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: run file does not exist; create it with write_run first")
    data = validate_curve(curve) if curve is not None else None
    with atomic_path(path) as tmp:
        shutil.copyfile(path, tmp)
        with h5py.File(tmp, "r+") as f:
            if data is not None:
                _write_curve(f, data)
            gs = f["snapshots"]
            start = len(gs)
            snaps = [validate_snapshot(s, start + i) for i, s in enumerate(snapshots)]
            for i, s in enumerate(snaps):
                _write_snapshot(gs, start + i, s)
            if restart is not None:
                _write_restart(f, restart)
            if snaps:
                _write_vtkhdf(f, snaps[-1])
    return path


def append_snapshot(
    path: str | os.PathLike, snapshot: Mapping[str, Any], restart: Mapping[str, Any] | None = None
) -> Path:
    """Append one snapshot (and optionally replace the restart state); atomic."""
    return update_run(path, snapshots=[snapshot], restart=restart)


def _decode(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode("utf-8")
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


@contextlib.contextmanager
def _open_run(path: Path) -> Iterator[h5py.File]:
    """Open a run file for reading; every way it can be wrong is a ValueError naming it."""
    if not path.exists():
        raise ValueError(f"{path}: run file not found (allowed: a RUN.h5 written by rocksph run)")
    if path.is_dir():
        raise ValueError(f"{path}: is a directory; allowed: a RUN.h5 file (e.g. {path}/run.h5)")
    if not h5py.is_hdf5(path):
        raise ValueError(f"{path}: not an HDF5 file (allowed: a RUN.h5 written by rocksph run)")
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise ValueError(f"{path}: cannot open the run file: {err}") from None
    with f:
        if _decode(f.attrs.get("format")) != FORMAT_NAME:
            raise ValueError(f"{path}: not a rocksph_jax run file (attribute 'format' missing)")
        try:
            yield f
        except (KeyError, tomllib.TOMLDecodeError) as err:
            raise ValueError(f"{path}: incomplete or damaged run file ({err})") from None


def read_run_case(path: str | os.PathLike) -> dict[str, Any]:
    """The case (nested dict of its TOML) stored in a run file, without reading the arrays."""
    path = Path(path)
    with _open_run(path) as f:
        return tomllib.loads(_decode(f["config"].attrs["case_toml"]))


def read_run(path: str | os.PathLike) -> dict[str, Any]:
    """Read a run file: {'meta', 'curve', 'snapshots', 'restart', 'provenance', 'path'}.

    `meta['case']` is parsed back from the stored TOML text; `restart` is None if absent.
    Raises ValueError naming the file if it is missing, a directory, not HDF5, not a run file,
    or lacks a group or dataset of the layout.
    """
    path = Path(path)
    with _open_run(path) as f:
        prov = {k: _decode(v) for k, v in f["provenance"].attrs.items()}
        params = {k: float(ds[()]) for k, ds in f["params"].items()}
        case = tomllib.loads(_decode(f["config"].attrs["case_toml"]))
        curve = {c: f["curve"][c][()] for c in CURVE_COLUMNS}
        snaps = []
        for key in sorted(f["snapshots"]):
            g = f["snapshots"][key]
            s: dict[str, Any] = {"step": int(g.attrs["step"]), "time_s": float(g.attrs["time_s"])}
            s.update({name: g[name][()] for name in SNAPSHOT_ARRAYS})
            snaps.append(s)
        restart = {k: ds[()] for k, ds in f["restart"].items()} if "restart" in f else None
        meta = {"version": prov["version"], "jax_version": prov["jax_version"],
                "dtype": prov["dtype"], "case": case, "params": params}
    return {"meta": meta, "curve": curve, "snapshots": snaps, "restart": restart,
            "provenance": prov, "path": str(path)}


# ----------------------------------------------------------------------------- VTK
def _vtk_point_arrays(snap: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Point data shared by VTKHDF and legacy VTK: SI units, stress tension positive."""
    s = np.asarray(snap["stress"], dtype=np.float64)
    xx, yy, xy, zz = s.T
    mean = (xx + yy + zz) / 3.0
    j2 = 0.5 * ((xx - mean) ** 2 + (yy - mean) ** 2 + (zz - mean) ** 2) + xy**2
    u = np.asarray(snap["displacement"], dtype=np.float64)
    return {
        "damage": np.asarray(snap["damage"], dtype=np.float64),
        "plastic_strain": np.asarray(snap["plastic_strain"], dtype=np.float64),
        "fail_mode": np.asarray(snap["fail_mode"], dtype=np.int32),
        "displacement": np.column_stack([u, np.zeros(len(u))]),
        "stress": s,
        "von_mises": np.sqrt(3.0 * j2),
    }


def _fmt_rows(a: np.ndarray) -> str:
    a = a.reshape(len(a), -1)
    return "\n".join(" ".join(repr(float(v)) for v in row) for row in a) + "\n"


def export_vtk(
    run: Mapping[str, Any], out_dir: str | os.PathLike, prefix: str = "snapshot"
) -> list[Path]:
    """Write each snapshot of `run` (a `read_run` result or a dict with 'snapshots') as legacy
    ASCII VTK POLYDATA with VERTICES (`<prefix>_NNNNNN.vtk`, coordinates in m, fields SI,
    stress tension positive as a symmetric 3x3 tensor) plus `<prefix>.vtk.series` listing the
    times (s) for ParaView. Returns the .vtk paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written, series = [], []
    for i, raw in enumerate(run["snapshots"]):
        snap = validate_snapshot(raw, i)
        pos = np.asarray(snap["positions"], dtype=np.float64)
        n = len(pos)
        pa = _vtk_point_arrays(snap)
        xx, yy, xy, zz = pa["stress"].T
        z = np.zeros(n)
        tensor = np.column_stack([xx, xy, z, xy, yy, z, z, z, zz])
        name = f"{prefix}_{i:06d}.vtk"
        with atomic_path(out / name) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as f:
            f.write("# vtk DataFile Version 3.0\n")
            f.write(f"rocksph_jax snapshot step {snap['step']} time {snap['time_s']!r} s\n")
            f.write("ASCII\nDATASET POLYDATA\n")
            f.write(f"FIELD FieldData 2\nTIME 1 1 double\n{snap['time_s']!r}\n")
            f.write(f"CYCLE 1 1 int\n{snap['step']}\n")
            f.write(f"POINTS {n} double\n")
            f.write(_fmt_rows(np.column_stack([pos, z])))
            f.write(f"VERTICES {n} {2 * n}\n")
            f.write("".join(f"1 {j}\n" for j in range(n)))
            f.write(f"POINT_DATA {n}\n")
            for key in ("damage", "plastic_strain", "von_mises"):
                f.write(f"SCALARS {key} double 1\nLOOKUP_TABLE default\n")
                f.write(_fmt_rows(pa[key]))
            f.write("SCALARS fail_mode int 1\nLOOKUP_TABLE default\n")
            f.write("\n".join(str(int(v)) for v in pa["fail_mode"]) + "\n")
            f.write("VECTORS displacement double\n")
            f.write(_fmt_rows(pa["displacement"]))
            f.write("TENSORS stress double\n")
            f.write(_fmt_rows(tensor))
        written.append(out / name)
        series.append({"name": name, "time": float(snap["time_s"])})
    with atomic_path(out / f"{prefix}.vtk.series") as tmp:
        tmp.write_text(json.dumps({"file-series-version": "1.0", "files": series}, indent=1))
    return written


# ----------------------------------------------------------------------------- lab curves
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
