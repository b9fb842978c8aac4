"""Legacy ASCII VTK export of a run's snapshots (ParaView: open the `.vtk.series` file).

numpy only; reads the snapshot dicts of `rocksph_jax.io.runfile.read_run`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from rocksph_jax.io.files import atomic_path
from rocksph_jax.io.runfile import validate_snapshot, vtk_point_arrays

__all__ = ["export_vtk"]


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
        pa = vtk_point_arrays(snap)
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
