"""rocksph_jax.io: the file formats (atomic writes, curve CSV, run file HDF5, VTK: VTKHDF, .vtu).

Imports nothing else of the project. The names below are the public I/O API; each lives in one
module of this folder.
"""

from rocksph_jax.io.curves import (
    CURVE_COLUMNS,
    CURVE_UNITS,
    param_unit,
    read_curve_csv,
    read_experimental_curve,
    validate_curve,
    validate_meta,
    write_curve_csv,
)
from rocksph_jax.io.files import atomic_path
from rocksph_jax.io.runfile import (
    FORMAT_NAME,
    FORMAT_VERSION,
    OPTIONAL_SNAPSHOT_ARRAYS,
    SNAPSHOT_ARRAYS,
    append_snapshot,
    read_run,
    read_run_case,
    update_run,
    validate_snapshot,
    write_run,
)
from rocksph_jax.io.vtk import export_vtk
from rocksph_jax.io.vtkhdf import POINT_ARRAY_UNITS, VTKHDF_VERSION

__all__ = [
    "CURVE_COLUMNS", "CURVE_UNITS", "FORMAT_NAME", "FORMAT_VERSION", "OPTIONAL_SNAPSHOT_ARRAYS",
    "POINT_ARRAY_UNITS", "SNAPSHOT_ARRAYS", "VTKHDF_VERSION",
    "append_snapshot", "atomic_path", "param_unit", "export_vtk", "read_curve_csv",
    "read_experimental_curve",
    "read_run", "read_run_case", "update_run", "validate_curve", "validate_meta",
    "validate_snapshot", "write_curve_csv", "write_run",
]
