"""The VTK view of snapshots: the point fields, and the run file's /VTKHDF time series.

numpy/h5py only. `point_arrays` is the one table of fields shared by the run file's /VTKHDF
group and the XML files of `rocksph_jax.io.vtk.export_vtk`, so ParaView shows the same arrays
whichever it opens.

/VTKHDF is a temporal VTKHDF 2.0 `UnstructuredGrid` of vertex cells (one per particle): every
snapshot is one step, one part per step. Version 2.0 is the first with temporal data (the
`Steps` group) and the oldest the readers of major version 2 accept without a warning: VTK 9.3+
(`vtkHDFReader`), ParaView 5.12+, pyvista through VTK. ParaView 5.11 (VTK 9.2) reads only 1.0 and
no time series. Layout (S steps, n_i particles in step i, N = sum n_i):

* attrs `Version` = [2, 0], `Type` = "UnstructuredGrid";
* `NumberOfPoints`, `NumberOfCells`, `NumberOfConnectivityIds` (S,) int64: n_i each;
* `Points` (N, 3) m (z = 0), `Connectivity` (N,) int64 (ids local to the step), `Offsets`
  (N + S,) int64 (0..n_i per step), `Types` (N,) uint8 (1, VTK_VERTEX);
* `PointData/<name>` (N, ...) (`point_arrays`), `FieldData/Step` (S,) int64 solver step;
* `Steps` (attr `NSteps` = S): `Values` (S,) time in s, `PartOffsets` (S,), `NumberOfParts` (S,),
  `PointOffsets` (S,), `CellOffsets` and `ConnectivityIdOffsets` (S, 1),
  `PointDataOffsets/<name>` (S,), `FieldDataOffsets/Step` (S,), `FieldDataSizes/Step` (S, 2).

Every dataset is chunked and resizable along its first axis so `append_vtkhdf` adds steps in
place.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import h5py
import numpy as np

__all__ = ["VTKHDF_VERSION", "POINT_ARRAY_UNITS", "STRESS_COMPONENTS", "point_arrays",
           "series_has_velocity", "write_vtkhdf", "append_vtkhdf", "can_append"]

VTKHDF_VERSION = (2, 0)

# name -> unit and layout of the VTK point arrays (the same in /VTKHDF and in .vtu files)
POINT_ARRAY_UNITS: dict[str, str] = {
    "displacement": "m, (n, 3), z = 0",
    "velocity": "m/s, (n, 3), z = 0; NaN where the run file has no velocity (format 1)",
    "stress": "Pa, tension positive, symmetric tensor (n, 6): XX, YY, ZZ, XY, YZ, XZ",
    "von_mises": "Pa, sqrt(3 J2) of the full 3D stress (sigma_zz included)",
    "damage": "1, in [0, 1]",
    "plastic_strain": "1",
    "fail_mode": "0 intact, 1 tensile first, 2 shear first (int32)",
}

STRESS_COMPONENTS = ("XX", "YY", "ZZ", "XY", "YZ", "XZ")


def series_has_velocity(snaps: Sequence[Mapping[str, Any]]) -> bool:
    """True if any snapshot carries `velocity` (then every step gets the array)."""
    return any("velocity" in s for s in snaps)


def _vec3(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    return np.column_stack([a, np.zeros(len(a))])


def point_arrays(snap: Mapping[str, Any], velocity: bool = True) -> dict[str, np.ndarray]:
    """VTK point data of one snapshot (SI, stress tension positive); see `POINT_ARRAY_UNITS`.

    `velocity`: include the velocity array; a snapshot without `velocity` (run files of format
    1) gets NaN there, so every step of a series has the same arrays.
    """
    s = np.asarray(snap["stress"], dtype=np.float64)
    xx, yy, xy, zz = s.T
    mean = (xx + yy + zz) / 3.0
    j2 = 0.5 * ((xx - mean) ** 2 + (yy - mean) ** 2 + (zz - mean) ** 2) + xy**2
    n = len(s)
    out = {"displacement": _vec3(snap["displacement"])}
    if velocity:
        v = snap.get("velocity")
        out["velocity"] = np.full((n, 3), np.nan) if v is None else _vec3(v)
    z = np.zeros(n)
    out |= {
        "stress": np.column_stack([xx, yy, zz, xy, z, z]),
        "von_mises": np.sqrt(3.0 * j2),
        "damage": np.asarray(snap["damage"], dtype=np.float64),
        "plastic_strain": np.asarray(snap["plastic_strain"], dtype=np.float64),
        "fail_mode": np.asarray(snap["fail_mode"], dtype=np.int32),
    }
    return out


def _empty(g: h5py.Group, name: str, trail: tuple[int, ...], dtype) -> None:
    g.create_dataset(name, shape=(0, *trail), maxshape=(None, *trail), dtype=dtype,
                     chunks=(max(1, 4096 // max(1, int(np.prod(trail)))), *trail))


def _push(ds: h5py.Dataset, rows: np.ndarray) -> None:
    """Append `rows` along axis 0."""
    start = ds.shape[0]
    ds.resize(start + len(rows), axis=0)
    ds[start:] = rows


def write_vtkhdf(f: h5py.File, snaps: Sequence[Mapping[str, Any]]) -> None:
    """(Re)create /VTKHDF holding every snapshot of `snaps` (validated dicts) as one step."""
    if "VTKHDF" in f:
        del f["VTKHDF"]
    if not snaps:
        return
    g = f.create_group("VTKHDF")
    g.attrs["Version"] = np.array(VTKHDF_VERSION, dtype=np.int64)
    t = b"UnstructuredGrid"
    g.attrs.create("Type", t, dtype=h5py.string_dtype("ascii", len(t)))
    for name in ("NumberOfPoints", "NumberOfCells", "NumberOfConnectivityIds", "Connectivity",
                 "Offsets"):
        _empty(g, name, (), np.int64)
    _empty(g, "Points", (3,), np.float64)
    _empty(g, "Types", (), np.uint8)
    st = g.create_group("Steps")
    st.attrs["NSteps"] = np.int64(0)
    _empty(st, "Values", (), np.float64)
    for name in ("PartOffsets", "NumberOfParts", "PointOffsets"):
        _empty(st, name, (), np.int64)
    for name in ("CellOffsets", "ConnectivityIdOffsets"):
        _empty(st, name, (1,), np.int64)
    pd, pdo = g.create_group("PointData"), st.create_group("PointDataOffsets")
    for name, a in point_arrays(snaps[0], series_has_velocity(snaps)).items():
        _empty(pd, name, a.shape[1:], a.dtype)
        pd[name].attrs["unit"] = POINT_ARRAY_UNITS[name]
        _empty(pdo, name, (), np.int64)
    _empty(g.create_group("FieldData"), "Step", (), np.int64)
    _empty(st.create_group("FieldDataOffsets"), "Step", (), np.int64)
    _empty(st.create_group("FieldDataSizes"), "Step", (2,), np.int64)
    append_vtkhdf(f, snaps)


def can_append(f: h5py.File, snaps: Sequence[Mapping[str, Any]]) -> bool:
    """True if /VTKHDF is this module's time series and has every array `snaps` need."""
    g = f.get("VTKHDF")
    if g is None or "Steps" not in g or tuple(g.attrs.get("Version", ())) != VTKHDF_VERSION:
        return False
    need = {"velocity"} if series_has_velocity(snaps) else set()
    return need <= set(g["PointData"])


def append_vtkhdf(f: h5py.File, snaps: Sequence[Mapping[str, Any]]) -> None:
    """Add `snaps` as new steps of /VTKHDF (see `can_append`); velocity NaN where absent."""
    g = f["VTKHDF"]
    st = g["Steps"]
    pd = g["PointData"]
    velocity = "velocity" in pd
    for snap in snaps:
        pos = np.asarray(snap["positions"], dtype=np.float64)
        n = len(pos)
        p0, c0, i = g["Points"].shape[0], g["Connectivity"].shape[0], st["Values"].shape[0]
        for name in ("NumberOfPoints", "NumberOfCells", "NumberOfConnectivityIds"):
            _push(g[name], np.array([n]))
        _push(g["Points"], _vec3(pos))
        _push(g["Connectivity"], np.arange(n))
        _push(g["Offsets"], np.arange(n + 1))
        _push(g["Types"], np.ones(n, dtype=np.uint8))  # VTK_VERTEX
        for name, a in point_arrays(snap, velocity).items():
            _push(st["PointDataOffsets"][name], np.array([pd[name].shape[0]]))
            _push(pd[name], a)
        _push(g["FieldData"]["Step"], np.array([int(snap["step"])]))
        _push(st["FieldDataOffsets"]["Step"], np.array([i]))
        _push(st["FieldDataSizes"]["Step"], np.array([[1, 1]]))
        _push(st["Values"], np.array([float(snap["time_s"])]))
        _push(st["PartOffsets"], np.array([i]))
        _push(st["NumberOfParts"], np.array([1]))
        _push(st["PointOffsets"], np.array([p0]))
        _push(st["CellOffsets"], np.array([[c0]]))
        _push(st["ConnectivityIdOffsets"], np.array([[c0]]))
        st.attrs["NSteps"] = np.int64(i + 1)
