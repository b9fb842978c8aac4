"""Host-side driver: `simulate` in chunks with progress, overflow retry, guards and snapshots.

A chunked run and one `simulate` call give the same numbers (the scan body is the same compiled
function; the state, XSPH correction included, is carried whole between chunks). After each
chunk the host checks:

* neighbour overflow (sticky flag): capacities grow to what the build reported and the chunk is
  rerun from its start, so no neighbour is ever dropped;
* non-finite values: the run stops with `SimulationError` naming the step, time and particle,
  after `on_failure` has been handed the last good state and curve.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from rocksph_jax.integrate import Record, rebuild_neighbours, simulate
from rocksph_jax.state import Model, Params, State

__all__ = [
    "SimulationError",
    "RunOutput",
    "run_chunked",
    "record_to_curve",
    "snapshot_of",
    "grow_capacity",
    "Progress",
]


class SimulationError(RuntimeError):
    """A run stopped on a guard (non-finite state, particle out of the domain)."""


@dataclasses.dataclass
class RunOutput:
    model: Model  # possibly with enlarged neighbour capacities
    state: State
    records: Record  # concatenated over all chunks (numpy leaves)
    snapshots: list[dict]
    wall_s: float
    retries: int


_jit_simulate = jax.jit(simulate, static_argnums=(0, 3))


def record_to_curve(model: Model, rec: Record) -> dict[str, np.ndarray]:
    """Records (SI, tension +) -> the I/O curve (compression positive, MPa, fractions)."""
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
    }


def snapshot_of(state: State, params: Params) -> dict:
    """Per-particle fields for the run file and figures (numpy, SI)."""
    from rocksph_jax.materials.mixed import weaken

    d = np.asarray(state.damage)
    return {
        "step": int(state.step),
        "time_s": float(state.step) * float(params.dt_s),
        "positions": np.asarray(state.positions, np.float64),
        "displacement": np.asarray(state.u, np.float64),
        "stress": np.asarray(weaken(state.sigma, state.damage), np.float64),
        "damage": d.astype(np.float64),
        "plastic_strain": np.asarray(state.eps_p, np.float64),
        "fail_mode": np.asarray(state.fail_mode, np.int32),
    }


def grow_capacity(model: Model, state: State) -> Model:
    """Capacities large enough for what the last builds reported (with 25 % headroom)."""
    nb = state.nbrs
    k = max(model.neighbour_capacity, int(math.ceil(int(nb.max_count) * 1.25 / 4)) * 4)
    c = max(model.cell_capacity, int(nb.max_cell_count) + 4)
    return model.replace(neighbour_capacity=k, cell_capacity=c)


def _with_capacity(model: Model, state: State) -> State:
    nbrs = rebuild_neighbours(model, state.X0, state.u)
    nbrs = dataclasses.replace(nbrs, n_builds=state.nbrs.n_builds + 1)
    return state.replace(nbrs=nbrs)


class Progress:
    """A one-line text progress bar with ETA on stderr (silent when disabled)."""

    def __init__(self, total: int, label: str = "run", enabled: bool = True):
        self.total, self.label, self.enabled = total, label, enabled
        self.t0 = time.perf_counter()

    def update(self, done: int, extra: str = "") -> None:
        if not self.enabled:
            return
        frac = done / max(self.total, 1)
        el = time.perf_counter() - self.t0
        eta = el / frac - el if frac > 0 else float("nan")
        bar = "#" * int(30 * frac)
        sys.stderr.write(
            f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}%  {el:6.1f}s elapsed  "
            f"ETA {eta:6.1f}s {extra}"
        )
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _first_bad(state: State) -> tuple[int, str]:
    for name in ("u", "v", "sigma", "rho"):
        a = np.asarray(getattr(state, name)).reshape(state.n, -1)
        bad = np.nonzero(~np.all(np.isfinite(a), axis=1))[0]
        if bad.size:
            return int(bad[0]), name
    return -1, ""


def run_chunked(
    model: Model,
    params: Params,
    state: State,
    n_steps: int,
    *,
    chunk_steps: int = 500,
    snapshot_every: int | None = None,
    progress: bool = True,
    label: str = "run",
    on_chunk: Callable[[Model, State, Record], None] | None = None,
    on_failure: Callable[[Model, State, Record], None] | None = None,
) -> RunOutput:
    """Run `n_steps` in chunks of `chunk_steps` (both multiples of model.record_every)."""
    rec_every = model.record_every
    if chunk_steps % rec_every or n_steps % rec_every:
        raise ValueError(
            f"n_steps ({n_steps}) and numerics.chunk_steps ({chunk_steps}) must be multiples "
            f"of numerics.record_every ({rec_every})"
        )
    if bool(state.nbrs.overflow):
        model = grow_capacity(model, state)
        state = _with_capacity(model, state)
    bar = Progress(n_steps, label, progress)
    t0 = time.perf_counter()
    records, snapshots, retries, done = [], [], 0, 0
    next_snap = snapshot_every
    while done < n_steps:
        n = min(chunk_steps, n_steps - done)
        new_state, rec = _jit_simulate(model, params, state, n)
        if bool(new_state.nbrs.overflow):
            model = grow_capacity(model, new_state)
            state = _with_capacity(model, state)
            retries += 1
            continue
        rec = jax.tree_util.tree_map(np.asarray, rec)
        if not np.all(rec.finite):
            good = _concat(records)
            if on_failure is not None:
                on_failure(model, state, good)
            i, field = _first_bad(new_state)
            k = int(np.argmin(rec.finite))
            t_bad = float(rec.time_s[k])
            raise SimulationError(
                f"non-finite {field} at particle {i} by step "
                f"{int(state.step) + (k + 1) * rec_every}"
                f" (t = {t_bad:.6e} s); last good state is step {int(state.step)}"
            )
        state, done = new_state, done + n
        records.append(rec)
        if on_chunk is not None:
            on_chunk(model, state, rec)
        if next_snap is not None and done >= next_snap:
            snapshots.append(snapshot_of(state, params))
            next_snap += snapshot_every
        bar.update(done)
    return RunOutput(model, state, _concat(records), snapshots, time.perf_counter() - t0, retries)


def _concat(records: list[Record]) -> Record | None:
    if not records:
        return None
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *records)


def restart_arrays(state: State) -> dict[str, np.ndarray]:
    """Flatten a state to named numpy arrays (for the run file's /restart group)."""
    leaves, _ = jax.tree_util.tree_flatten_with_path(state)
    out = {}
    for path, leaf in leaves:
        name = "_".join(str(getattr(p, "name", getattr(p, "key", p))) for p in path)
        out[name] = np.asarray(leaf)
    return out


def state_from_arrays(template: State, arrays: dict[str, np.ndarray]) -> State:
    """Inverse of `restart_arrays` given a template state of the same model (bit-exact)."""
    leaves, treedef = jax.tree_util.tree_flatten_with_path(template)
    new = []
    for path, leaf in leaves:
        name = "_".join(str(getattr(p, "name", getattr(p, "key", p))) for p in path)
        if name not in arrays:
            raise ValueError(f"restart data lacks '{name}'")
        a = arrays[name]
        if a.shape != leaf.shape:
            raise ValueError(f"restart '{name}' has shape {a.shape}, expected {leaf.shape}")
        new.append(jnp.asarray(a, dtype=leaf.dtype))
    return jax.tree_util.tree_unflatten(treedef, new)
