"""The run file: one HDF5 file per run (`run.h5`): case, parameters, curve, snapshots, restart.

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
  (N, 2) m, `velocity` (N, 2) m/s, `stress` (N, 4) Pa *tension positive*, columns xx, yy, xy,
  zz, `damage` (N,) in [0, 1], `plastic_strain` (N,), `fail_mode` (N,) int: 0 intact, 1 tensile
  first, 2 shear first. `velocity` is optional (`OPTIONAL_SNAPSHOT_ARRAYS`): run files of format
  1 have none, and `read_run` then leaves it out of the dict.
* **meta**: dict with `version`, `jax_version`, `dtype` (str), optional `xla_math` ("reassociate"
  or "strict", `rocksph_jax.sph.compile_options`), `case` (the resolved case as the
  nested dict of its TOML; TOML has no null, so keys whose value is None are left out of the
  stored text) and `params` (name -> float, SI; the unit is read from the name's suffix).

HDF5 layout (`write_run` / `read_run`, attrs `format`, `format_version` = 2): /config (attr
`case_toml` + the case as nested groups and attributes), /params (scalar datasets with a `unit`
attr), /curve (1D datasets), /snapshots/NNNNNN (index in save order; attrs `step`, `time_s`; one
dataset per snapshot array, attr `unit`), /restart (flat solver-state arrays, exact dtypes),
/provenance (attrs), and /VTKHDF: every snapshot as one step of a temporal VTKHDF 2.0
UnstructuredGrid of vertex cells (`rocksph_jax.io.vtkhdf`), so ParaView 5.12+ opens the run file
as a time series (`pyvista.read(path, force_ext=".vtkhdf")`, `vtk.vtkHDFReader`). `write_run`
writes it whole; `update_run` appends the new steps in place (and rebuilds it from /snapshots
when the file has an older /VTKHDF). Format 1 files (no velocity, /VTKHDF of the last snapshot
only) read the same way. `rocksph_jax.io.vtk.export_vtk` writes the snapshots as XML .vtu files
plus a .pvd time series (ParaView, pyvista, meshio).
"""


from __future__ import annotations

import contextlib
import datetime
import json
import os
import platform
import shutil
import socket
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from rocksph_jax.io.curves import (
    CURVE_COLUMNS,
    CURVE_UNITS,
    LATER_COLUMNS,
    param_unit,
    validate_curve,
    validate_meta,
)
from rocksph_jax.io.files import atomic_path
from rocksph_jax.io.vtkhdf import append_vtkhdf, can_append, write_vtkhdf

__all__ = [
    "SNAPSHOT_ARRAYS", "OPTIONAL_SNAPSHOT_ARRAYS", "FORMAT_NAME", "FORMAT_VERSION",
    "validate_snapshot", "write_run",
    "update_run", "append_snapshot", "read_run", "read_run_case",
]

FORMAT_NAME = "rocksph_jax run"
FORMAT_VERSION = 2  # 2: snapshots carry `velocity`, /VTKHDF holds every snapshot (1 reads too)

# name -> (trailing shape, unit, integer?)
SNAPSHOT_ARRAYS: dict[str, tuple[tuple[int, ...], str, bool]] = {
    "positions": ((2,), "m", False),
    "displacement": ((2,), "m", False),
    "velocity": ((2,), "m/s", False),
    "stress": ((4,), "Pa, tension positive, columns xx, yy, xy, zz", False),
    "damage": ((), "1, in [0, 1]", False),
    "plastic_strain": ((), "1", False),
    "fail_mode": ((), "0 intact, 1 tensile first, 2 shear first", True),
}
# arrays a snapshot may lack: run files of format 1 have no velocity
OPTIONAL_SNAPSHOT_ARRAYS = ("velocity",)


def validate_snapshot(snap: Mapping[str, Any], index: int = 0) -> dict[str, Any]:
    """Check the snapshot contract (keys, shapes, fail_mode values); return numpy copies.

    An optional array (`OPTIONAL_SNAPSHOT_ARRAYS`) that is absent stays absent."""
    need = ("step", "time_s", *(k for k in SNAPSHOT_ARRAYS if k not in OPTIONAL_SNAPSHOT_ARRAYS))
    missing = [k for k in need if k not in snap]
    if missing:
        raise ValueError(f"snapshot {index}: missing key(s) {missing}; required {list(need)}")
    out: dict[str, Any] = {"step": int(snap["step"]), "time_s": float(snap["time_s"])}
    n = np.shape(snap["positions"])[0] if np.ndim(snap["positions"]) >= 1 else -1
    for name, (trail, _unit, is_int) in SNAPSHOT_ARRAYS.items():
        if name not in snap and name in OPTIONAL_SNAPSHOT_ARRAYS:
            continue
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



def _provenance(meta: Mapping[str, Any]) -> dict[str, str]:
    return {
        "version": str(meta["version"]), "jax_version": str(meta["jax_version"]),
        "dtype": str(meta["dtype"]), "xla_math": str(meta.get("xla_math", "unrecorded")),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "host": socket.gethostname(), "python": platform.python_version(),
        "numpy": np.__version__, "h5py": h5py.__version__,
    }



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


def _write_snapshot(group: h5py.Group, index: int, snap: Mapping[str, Any]) -> None:
    g = group.create_group(f"{index:06d}")
    g.attrs["step"] = int(snap["step"])
    g.attrs["time_s"] = float(snap["time_s"])
    for name, (_trail, unit, _is_int) in SNAPSHOT_ARRAYS.items():
        if name not in snap:  # an optional array (validated before)
            continue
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
        write_vtkhdf(f, snaps)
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
            if snaps and can_append(f, snaps):
                append_vtkhdf(f, snaps)
            elif snaps:  # an older /VTKHDF (last snapshot only, or without velocity): rebuild
                write_vtkhdf(f, _read_snapshots(f))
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


def _read_snapshots(f: h5py.File) -> list[dict[str, Any]]:
    """/snapshots in save order; an optional array the file lacks is left out of the dict."""
    snaps = []
    for key in sorted(f["snapshots"]):
        g = f["snapshots"][key]
        s: dict[str, Any] = {"step": int(g.attrs["step"]), "time_s": float(g.attrs["time_s"])}
        s.update({name: g[name][()] for name in SNAPSHOT_ARRAYS
                  if name in g or name not in OPTIONAL_SNAPSHOT_ARRAYS})
        snaps.append(s)
    return snaps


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
        n = len(f["curve"][CURVE_COLUMNS[0]])
        curve = {c: f["curve"][c][()] if c in f["curve"] or c not in LATER_COLUMNS
                 else np.full(n, np.nan) for c in CURVE_COLUMNS}
        snaps = _read_snapshots(f)
        restart = {k: ds[()] for k, ds in f["restart"].items()} if "restart" in f else None
        meta = {"version": prov["version"], "jax_version": prov["jax_version"],
                "dtype": prov["dtype"], "case": case, "params": params}
    return {"meta": meta, "curve": curve, "snapshots": snaps, "restart": restart,
            "provenance": prov, "path": str(path)}
