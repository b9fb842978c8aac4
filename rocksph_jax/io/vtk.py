"""XML VTK export of a run's snapshots: one `.vtu` per snapshot plus a `.pvd` time series.

numpy only (the XML is written here; meshio, pyvista, vtk and ParaView read it back). Reads the
snapshot dicts of `rocksph_jax.io.runfile.read_run`; the point fields are those of the run
file's /VTKHDF group (`rocksph_jax.io.vtkhdf.point_arrays`).

Each `.vtu` is an UnstructuredGrid of vertex cells (one per particle), points in m (z = 0), data
arrays inline: base64 binary (default; little endian, UInt64 headers, no compression) or ascii
(shortest round-trip decimal). FieldData holds `TimeValue` (s) and `Step`. The `.pvd` lists the
files with their times (s): open it in ParaView, or `pyvista.read("snapshot.pvd")`.
"""

from __future__ import annotations

import base64
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from rocksph_jax.io.files import atomic_path
from rocksph_jax.io.runfile import validate_snapshot
from rocksph_jax.io.vtkhdf import STRESS_COMPONENTS, point_arrays, series_has_velocity

__all__ = ["export_vtk"]

_VTK_TYPE = {np.dtype("<f8"): "Float64", np.dtype("<i8"): "Int64", np.dtype("<i4"): "Int32",
             np.dtype("uint8"): "UInt8"}


def _data_array(name: str | None, a: np.ndarray, binary: bool, extra: str = "") -> str:
    """One <DataArray> element, values row-major (tuples of `a.shape[1]` components)."""
    a = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<"))
    ncomp = 1 if a.ndim == 1 else a.shape[1]
    head = f'<DataArray type="{_VTK_TYPE[a.dtype]}"'
    head += f' Name="{name}"' if name else ""
    head += f' NumberOfComponents="{ncomp}"{extra} format="{"binary" if binary else "ascii"}">'
    if binary:
        raw = a.tobytes()
        body = base64.b64encode(np.uint64(len(raw)).astype("<u8").tobytes() + raw).decode()
    elif np.issubdtype(a.dtype, np.floating):
        body = " ".join(repr(float(v)) for v in a.ravel())
    else:
        body = " ".join(str(int(v)) for v in a.ravel())
    return f"{head}\n{body}\n</DataArray>\n"


def _vtu_text(snap: Mapping[str, Any], velocity: bool, binary: bool) -> str:
    pos = np.asarray(snap["positions"], dtype=np.float64)
    n = len(pos)
    parts = ['<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="1.0" '
             'byte_order="LittleEndian" header_type="UInt64">\n<UnstructuredGrid>\n<FieldData>\n']
    parts.append(_data_array("TimeValue", np.array([float(snap["time_s"])]), False,
                             ' NumberOfTuples="1"'))
    parts.append(_data_array("Step", np.array([int(snap["step"])], dtype=np.int64), False,
                             ' NumberOfTuples="1"'))
    parts.append(f'</FieldData>\n<Piece NumberOfPoints="{n}" NumberOfCells="{n}">\n<Points>\n')
    parts.append(_data_array(None, np.column_stack([pos, np.zeros(n)]), binary))
    parts.append("</Points>\n<Cells>\n")
    parts.append(_data_array("connectivity", np.arange(n, dtype=np.int64), binary))
    parts.append(_data_array("offsets", np.arange(1, n + 1, dtype=np.int64), binary))
    parts.append(_data_array("types", np.ones(n, dtype=np.uint8), binary))  # VTK_VERTEX
    parts.append('</Cells>\n<PointData Scalars="damage" Vectors="displacement">\n')
    names = "".join(f' ComponentName{i}="{c}"' for i, c in enumerate(STRESS_COMPONENTS))
    for name, a in point_arrays(snap, velocity).items():
        parts.append(_data_array(name, a, binary, names if name == "stress" else ""))
    parts.append("</PointData>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")
    return "".join(parts)


def export_vtk(
    run: Mapping[str, Any], out_dir: str | os.PathLike, prefix: str = "snapshot",
    binary: bool = True,
) -> list[Path]:
    """Write each snapshot of `run` (a `read_run` result or a dict with 'snapshots') as
    `<prefix>_NNNNNN.vtu` (XML UnstructuredGrid of vertex cells; fields SI, stress tension
    positive as a symmetric tensor XX, YY, ZZ, XY, YZ, XZ) and `<prefix>.pvd`, the time series
    (times in s). Velocity is NaN in snapshots without one (run files of format 1) and left out
    when no snapshot has it. `binary`: base64 binary arrays, else ascii. Returns the paths
    written, the .pvd last."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    snaps = [validate_snapshot(raw, i) for i, raw in enumerate(run["snapshots"])]
    velocity = series_has_velocity(snaps)
    written, entries = [], []
    for i, snap in enumerate(snaps):
        name = f"{prefix}_{i:06d}.vtu"
        with atomic_path(out / name) as tmp:
            tmp.write_text(_vtu_text(snap, velocity, binary), encoding="ascii")
        written.append(out / name)
        entries.append(f'<DataSet timestep="{float(snap["time_s"])!r}" group="" part="0" '
                       f'file="{name}"/>\n')
    pvd = out / f"{prefix}.pvd"
    with atomic_path(pvd) as tmp:
        tmp.write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" '
                       'byte_order="LittleEndian">\n<Collection>\n' + "".join(entries)
                       + "</Collection>\n</VTKFile>\n", encoding="ascii")
    return [*written, pvd]
