"""Records -> curves, snapshots and restart data, and the one writer of a run's files.

Every run, a single `rocksph run` or a point of a study, writes its folder through
`write_run_files`: `case.toml` (the resolved case), `run.h5` (case, parameters, curve,
snapshots, restart state with the capacities in use) and `stress_strain.csv`, each atomically
(`rocksph_jax.io.atomic_path`). A run file written here continues with `rocksph run --restart`.

Units: records are SI, tension positive (`rocksph_jax.sph.integrate.Record`); curves are the
I/O convention, compression positive, stress in MPa, strains as fractions
(`rocksph_jax.io.CURVE_COLUMNS`).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rocksph_jax import __version__, io
from rocksph_jax.case import config
from rocksph_jax.report.metrics import run_summary
from rocksph_jax.sph import compile_options
from rocksph_jax.sph.integrate import Record
from rocksph_jax.sph.materials.mixed import weaken
from rocksph_jax.sph.state import Model, Params, State

__all__ = [
    "record_to_curve", "concat_curves", "empty_curve", "snapshot_of", "restart_arrays",
    "state_from_arrays", "restart_data", "model_from_restart", "params_dict", "run_meta",
    "write_case", "write_run_files",
]

# restart keys that carry the capacities in use (so a continued run compiles the same program);
# a ghost capacity of None (sized from the lattice) is stored as 0
_MODEL_KEYS = (("neighbour_capacity", int), ("cell_capacity", int), ("ghost_capacity", int),
               ("grid_margin_m", float))
_NONE = 0


def record_to_curve(model: Model, rec: Record) -> dict[str, np.ndarray]:
    """Records (SI, tension +; leaves of shape (n_records,)) -> the I/O curve (compression
    positive, MPa, fractions; float64 arrays of shape (n_records,))."""
    r = jax.tree_util.tree_map(np.asarray, rec)
    f64 = lambda a: np.asarray(a, np.float64)  # noqa: E731
    return {
        "axial_strain": f64(r.top_disp_m) / model.height_m,
        "axial_stress_MPa": f64(r.top_force_n_m) / model.width_m / 1e6,
        "lateral_strain": -f64(r.lateral_strain),
        "time_s": f64(r.time_s),
        "top_force_N_per_m": f64(r.top_force_n_m),
        "bottom_force_N_per_m": f64(r.bottom_force_n_m),
        "kinetic_energy": f64(r.kinetic_energy_j_m),
        "external_work": f64(r.external_work_j_m),
        "tensile_failed": f64(r.tensile_failed),
        "shear_failed": f64(r.shear_failed),
    }


def empty_curve() -> dict[str, np.ndarray]:
    """A curve with no samples (every column of length 0)."""
    return {k: np.zeros(0) for k in io.CURVE_COLUMNS}


def concat_curves(parts: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Join curves sample-wise (a resumed run's stored curve + the new chunks)."""
    if not parts:
        return empty_curve()
    return {k: np.concatenate([p[k] for p in parts]) for k in io.CURVE_COLUMNS}


def snapshot_of(state: State, params: Params) -> dict:
    """Per-particle fields for the run file and figures (numpy, SI; shapes as
    `rocksph_jax.io.SNAPSHOT_ARRAYS`)."""
    d = np.asarray(state.damage)
    return {
        "step": int(state.step),
        "time_s": float(state.step) * float(params.dt_s),
        "positions": np.asarray(state.positions, np.float64),
        "displacement": np.asarray(state.u, np.float64),
        "velocity": np.asarray(state.v, np.float64),
        "stress": np.asarray(weaken(state.sigma, state.damage), np.float64),
        "damage": d.astype(np.float64),
        "plastic_strain": np.asarray(state.eps_p, np.float64),
        "fail_mode": np.asarray(state.fail_mode, np.int32),
    }


def _leaf_name(path) -> str:
    return "_".join(str(getattr(p, "name", getattr(p, "key", p))) for p in path)


# leaves added to the state after run files existed: an older restart takes the template's
_LATER_LEAVES = ("flaw_log_draw", "nbrs_skin_fraction")


def restart_arrays(state: State) -> dict[str, np.ndarray]:
    """Flatten a state to named numpy arrays (for the run file's /restart group)."""
    leaves, _ = jax.tree_util.tree_flatten_with_path(state)
    return {_leaf_name(path): np.asarray(leaf) for path, leaf in leaves}


def state_from_arrays(template: State, arrays: Mapping[str, np.ndarray]) -> State:
    """Inverse of `restart_arrays` given a template state of the same model (bit-exact)."""
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    new = []
    for path, leaf in leaves:
        name = _leaf_name(path)
        if name not in arrays and name in _LATER_LEAVES:  # run files written before them
            new.append(leaf)  # the template's: the case's seed's draws; the full skin
            continue
        if name not in arrays:
            raise ValueError(f"restart data lacks '{name}'")
        a = arrays[name]
        if a.shape != leaf.shape:
            raise ValueError(f"restart '{name}' has shape {a.shape}, expected {leaf.shape}")
        new.append(jnp.asarray(a, dtype=leaf.dtype))
    return jax.tree_util.tree_unflatten(treedef, new)


def restart_data(model: Model, state: State) -> dict[str, np.ndarray]:
    """The /restart group: the state's arrays plus `model_<capacity>` for every capacity."""
    out = restart_arrays(state)
    for name, kind in _MODEL_KEYS:
        value = getattr(model, name)
        out[f"model_{name}"] = np.asarray(_NONE if value is None else value,
                                          np.float64 if kind is float else np.int64)
    return out


def model_from_restart(model: Model, restart: Mapping[str, Any]) -> Model:
    """`model` with the capacities stored in a restart group (older files lack some keys:
    those keep the model's own value)."""
    values = {name: kind(restart[f"model_{name}"]) for name, kind in _MODEL_KEYS
              if f"model_{name}" in restart}
    if values.get("ghost_capacity") == _NONE:
        values["ghost_capacity"] = None
    return model.replace(**values)


def params_dict(params: Params) -> dict[str, float]:
    """Params -> {field: float} (SI; the unit is in the field's name)."""
    return {f.name: float(getattr(params, f.name)) for f in dataclasses.fields(Params)}


def run_meta(setup: config.Setup, params: Params | None = None) -> dict:
    """The meta block of a run's files (versions, dtype, resolved case, SI parameters)."""
    return {
        "version": __version__,
        "jax_version": jax.__version__,
        "xla_math": compile_options.describe(),
        "dtype": setup.model.dtype,
        "case": setup.case,
        "params": params_dict(setup.params if params is None else params),
    }


def write_case(out_dir: str | Path, case: Mapping[str, Any]) -> Path:
    """Write `case.toml` (the fully resolved case) atomically."""
    path = Path(out_dir) / "case.toml"
    with io.atomic_path(path) as tmp:
        tmp.write_text(config.case_to_toml(case), encoding="utf-8")
    return path


def write_run_files(out_dir: str | Path, meta: Mapping[str, Any], curve: Mapping[str, Any],
                    snapshots: Sequence[Mapping[str, Any]], model: Model, state: State, *,
                    csv: bool = True, case: bool = False, written: int | None = None) -> list[Path]:
    """Write a run's `run.h5` (with its restart data) and, with `csv`, `stress_strain.csv`;
    with `case`, `case.toml` first. Every file atomically; returns the paths written.

    `written` (an int): run.h5 already holds this run with `snapshots[:written]` (an earlier
    call of the same run); only the curve and the restart data are replaced and the later
    snapshots appended (`io.update_run`), so a long run's periodic saves do not re-compress
    every snapshot each time. The file is the same as a whole write's."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = [write_case(out, meta["case"])] if case else []
    if written is None:
        files.append(io.write_run(out / "run.h5", meta, curve, list(snapshots),
                                  restart_data(model, state)))
    elif not 0 <= written <= len(snapshots):
        raise ValueError(f"written = {written} is out of range: allowed 0 to "
                         f"{len(snapshots)} (the snapshots given)")
    else:
        files.append(io.update_run(out / "run.h5", curve=curve,
                                   snapshots=list(snapshots[written:]),
                                   restart=restart_data(model, state)))
    if csv:
        files.append(io.write_curve_csv(out / "stress_strain.csv", curve, meta))
        files.append(write_summary(out / "summary.json", curve, snapshots))
    return files


def write_summary(path: str | Path, curve: Mapping[str, Any],
                  snapshots: Sequence[Mapping[str, Any]] = ()) -> Path:
    """`summary.json`: `report.metrics.run_summary` of the curve (units in the key names;
    null where an event did not happen), atomically."""
    path = Path(path)
    with io.atomic_path(path) as tmp:
        tmp.write_text(json.dumps(run_summary(curve, snapshots), indent=1) + "\n",
                       encoding="utf-8")
    return path
