"""Host-side driver: `simulate` in chunks with progress, overflow retry, guards and snapshots.

A chunked run and one `simulate` call give the same numbers (the scan body is the same compiled
function; the state, XSPH correction included, is carried whole between chunks). After each
chunk the host checks:

* neighbour overflow (sticky flag): capacities grow to what the build reported and the chunk is
  rerun from its start, so no neighbour is ever dropped;
* non-finite values, a particle faster than the P-wave speed, or a particle that left the
  domain: the run stops with `SimulationError` naming the step, time and particle, after
  `on_failure` has been handed the last good state and curve;
* a neighbour (or cell) capacity that would have to grow beyond `MAX_CAPACITY_FACTOR` times the
  lattice count: the run stops with `SimulationError` naming the capacity needed (particles
  crowding that much is a collapse, not rock).

Guards (decided here, documented in docs/robustness.md):

* speed: max |v| > `SPEED_LIMIT_OVER_CL` * c_l, c_l = sqrt((K + 4G/3) / rho). The time step is
  fixed from c_l + platen speed; a particle at c_l doubles the effective Courant number (0.3 ->
  0.6 > 0.5), and no rock fragment in a quasi-static test moves at the P-wave speed (particle
  velocities are strain x c_l, ~10 m/s). Checked on every record (`Record.max_speed_m_s`).
* domain: a particle farther than `DOMAIN_MARGIN` * max(width, height) outside the specimen
  box [0, width] x [0, height] (its reference box). Checked on the host after every chunk from
  the state's positions.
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
    "capacity_limits",
    "SPEED_LIMIT_OVER_CL",
    "DOMAIN_MARGIN",
    "MAX_CAPACITY_FACTOR",
    "RunOutput",
    "run_chunked",
    "record_to_curve",
    "snapshot_of",
    "grow_capacity",
    "Progress",
]


SPEED_LIMIT_OVER_CL = 1.0  # max particle speed, in units of the P-wave speed c_l
DOMAIN_MARGIN = 1.0  # how far outside the specimen box a particle may go, x max(width, height)
MAX_CAPACITY_FACTOR = 8.0  # neighbour / cell capacity limit, x the lattice count
MAX_RETRIES_PER_CHUNK = 8


class SimulationError(RuntimeError):
    """A run stopped on a guard. Attributes: `kind` ('non-finite', 'speed', 'domain',
    'capacity'), `step` and `time_s` (where it was detected), `particle` (index, -1 if none),
    `last_good_step`, `records` (the Record of the good chunks, numpy, or None), `state` (the
    last good State) and `model` (with the capacities in use)."""

    def __init__(self, message: str, *, kind: str, step: int, time_s: float, particle: int = -1,
                 last_good_step: int = 0, records: Record | None = None,
                 state: State | None = None, model: Model | None = None):
        super().__init__(message)
        self.kind, self.step, self.time_s, self.particle = kind, step, time_s, particle
        self.last_good_step, self.records, self.state, self.model = (
            last_good_step, records, state, model)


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
    """Capacities large enough for what the last builds reported (with 25 % headroom), and a
    cell grid that covers every particle (particles beyond the grid are clamped into its
    border cells, where they crowd)."""
    nb = state.nbrs
    k = max(model.neighbour_capacity, int(math.ceil(int(nb.max_count) * 1.25 / 4)) * 4)
    c = max(model.cell_capacity, int(nb.max_cell_count) + 4)
    margin = model.grid_margin_m
    outside = _outside_distance(model, state)
    if np.isfinite(outside) and outside > max(margin, 2 * model.cutoff_m):
        margin = min(1.25 * outside + model.cutoff_m,
                     DOMAIN_MARGIN * max(model.width_m, model.height_m) + model.cutoff_m)
    ghost = model.ghost_capacity
    if (bool(nb.overflow) and int(nb.max_count) <= model.neighbour_capacity
            and int(nb.max_cell_count) <= model.cell_capacity):  # the ghost-platen band overflowed
        from rocksph_jax.contact import ghost_band_capacity

        ghost = 2 * (ghost or ghost_band_capacity(model))
    return model.replace(neighbour_capacity=k, cell_capacity=c, grid_margin_m=float(margin),
                         ghost_capacity=ghost)


def capacity_limits(model: Model) -> tuple[int, int]:
    """(neighbour, cell) capacities beyond which the runner gives up: `MAX_CAPACITY_FACTOR` x
    the lattice count within the list radius (2h + skin) and within one cell (side = radius),
    or the model's own capacities if they are larger. A solid never packs that densely."""
    r = model.cutoff_m / model.dx_m
    k = 4 * math.ceil(MAX_CAPACITY_FACTOR * math.pi * r * r / 4)
    c = math.ceil(MAX_CAPACITY_FACTOR * r * r)
    return max(k, model.neighbour_capacity), max(c, model.cell_capacity)


def _outside_distance(model: Model, state: State) -> float:
    """Largest distance (m) of a particle outside the box [0, width] x [0, height]."""
    p = np.asarray(state.X0, np.float64) + np.asarray(state.u, np.float64)
    d = _outside(model, p)
    return float(np.max(d)) if d.size else 0.0


def _outside(model: Model, p: np.ndarray) -> np.ndarray:
    dx = np.maximum(np.maximum(-p[:, 0], p[:, 0] - model.width_m), 0.0)
    dy = np.maximum(np.maximum(-p[:, 1], p[:, 1] - model.height_m), 0.0)
    return np.hypot(dx, dy)


def _with_capacity(model: Model, state: State) -> State:
    nbrs = rebuild_neighbours(model, state.X0, state.u)
    nbrs = dataclasses.replace(nbrs, n_builds=state.nbrs.n_builds + 1)
    return state.replace(nbrs=nbrs)


class Progress:
    """A one-line text progress bar with ETA on stderr (silent when disabled)."""

    def __init__(self, total: int, label: str = "run", enabled: bool = True):
        self.total, self.label, self.enabled = total, label, enabled
        self.t0 = time.perf_counter()
        self.open = False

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
        self.open = done < self.total
        if not self.open:
            sys.stderr.write("\n")
        sys.stderr.flush()

    def close(self) -> None:
        """End an unfinished bar's line (so a following message starts on its own line)."""
        if self.enabled and self.open:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self.open = False


def _first_bad(state: State) -> tuple[int, str]:
    for name in ("u", "v", "sigma", "rho"):
        a = np.asarray(getattr(state, name)).reshape(state.n, -1)
        bad = np.nonzero(~np.all(np.isfinite(a), axis=1))[0]
        if bad.size:
            return int(bad[0]), name
    return -1, ""


def _guard_failure(model: Model, params: Params, state: State, new_state: State,
                   rec: Record) -> tuple[str, str, int, float, int] | None:
    """(kind, message, step, time, particle) of the first guard the chunk `rec` tripped."""
    every = model.record_every
    start = int(state.step)
    finite = np.asarray(rec.finite, bool)
    speed = np.asarray(rec.max_speed_m_s, np.float64)
    c_l = float(params.p_wave_speed_m_s)
    limit = SPEED_LIMIT_OVER_CL * c_l
    k_nan = int(np.argmin(finite)) if not finite.all() else None
    fast = speed > limit
    k_fast = int(np.argmax(fast)) if fast.any() else None
    tail = f"; last good state is step {start}"
    if k_nan is not None and (k_fast is None or k_nan <= k_fast):
        i, field = _first_bad(new_state)
        step, t = start + (k_nan + 1) * every, float(rec.time_s[k_nan])
        return ("non-finite", f"non-finite {field or 'value'} at particle {i} by step {step} "
                f"(t = {t:.6e} s){tail}", step, t, i)
    if k_fast is not None:
        v = np.asarray(new_state.v, np.float64)
        vn = np.where(np.isfinite(v).all(axis=1), np.hypot(v[:, 0], v[:, 1]), -1.0)
        i = int(np.argmax(vn))
        step, t = start + (k_fast + 1) * every, float(rec.time_s[k_fast])
        return ("speed", f"particle speed {speed[k_fast]:.4g} m/s by step {step} (t = {t:.6e} "
                f"s) exceeds the limit {limit:.4g} m/s (the P-wave speed c_l = {c_l:.4g} m/s; "
                f"the fixed time step no longer resolves it); fastest particle at step "
                f"{int(new_state.step)}: {i} ({vn[i]:.4g} m/s){tail}", step, t, i)
    p = np.asarray(new_state.X0, np.float64) + np.asarray(new_state.u, np.float64)
    out = _outside(model, p)
    margin = DOMAIN_MARGIN * max(model.width_m, model.height_m)
    if out.size and out.max() > margin:
        i = int(np.argmax(out))
        step, t = int(new_state.step), float(rec.time_s[-1])
        return ("domain", f"particle {i} left the domain by step {step} (t = {t:.6e} s): at "
                f"({p[i, 0] * 1e3:.4g}, {p[i, 1] * 1e3:.4g}) mm, {out[i] * 1e3:.4g} mm outside "
                f"the specimen box [0, {model.width_m * 1e3:.4g}] x [0, "
                f"{model.height_m * 1e3:.4g}] mm; allowed up to {margin * 1e3:.4g} mm "
                f"({DOMAIN_MARGIN:g} x the specimen size){tail}", step, t, i)
    return None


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
    """Run `n_steps` in chunks of `chunk_steps` (both multiples of model.record_every).

    Raises `SimulationError` (after calling `on_failure(model, last_good_state, good_records)`)
    when a guard trips (see the module docstring).
    """
    rec_every = model.record_every
    if chunk_steps % rec_every or n_steps % rec_every:
        raise ValueError(
            f"n_steps ({n_steps}) and numerics.chunk_steps ({chunk_steps}) must be multiples "
            f"of numerics.record_every ({rec_every})"
        )
    k_limit, c_limit = capacity_limits(model)
    bar = Progress(n_steps, label, progress)
    t0 = time.perf_counter()
    records, snapshots, retries, done = [], [], 0, 0
    next_snap = snapshot_every

    def fail(kind, message, step, t, particle, model, state):
        good = _concat(records)
        if on_failure is not None:
            on_failure(model, state, good)
        raise SimulationError(message, kind=kind, step=step, time_s=t, particle=particle,
                              last_good_step=int(state.step), records=good, state=state,
                              model=model)

    def grow(model, state, reported, tries):
        """Enlarged model for the overflow `reported` (a state whose build overflowed)."""
        nb = reported.nbrs
        need_k, need_c = int(nb.max_count), int(nb.max_cell_count)
        if need_k > k_limit or need_c > c_limit or tries >= MAX_RETRIES_PER_CHUNK:
            t = float(state.step) * float(params.dt_s)
            fail("capacity",
                 f"neighbour overflow not recoverable at step {int(state.step)} (t = {t:.6e} s):"
                 f" neighbour capacity needed {need_k} (limit {k_limit}, in use "
                 f"{model.neighbour_capacity}), cell capacity needed {need_c} (limit {c_limit}, "
                 f"in use {model.cell_capacity}) after {tries} retries; particles are crowding "
                 f"(a collapse or blow-up); set numerics.neighbour_capacity = "
                 f"{4 * math.ceil(need_k / 4)} to force it; last good state is step "
                 f"{int(state.step)}", int(state.step), t, -1, model, state)
        new = grow_capacity(model, reported)
        return new.replace(neighbour_capacity=min(new.neighbour_capacity, max(k_limit, need_k)),
                           cell_capacity=min(new.cell_capacity, max(c_limit, need_c)))

    try:
        tries = 0
        while bool(state.nbrs.overflow):
            model = grow(model, state, state, tries)
            state, tries = _with_capacity(model, state), tries + 1
        while done < n_steps:
            n = min(chunk_steps, n_steps - done)
            new_state, rec = _jit_simulate(model, params, state, n)
            if bool(new_state.nbrs.overflow):
                model = grow(model, state, new_state, tries)
                state = _with_capacity(model, state)
                retries, tries = retries + 1, tries + 1
                continue
            tries = 0
            rec = jax.tree_util.tree_map(np.asarray, rec)
            bad = _guard_failure(model, params, state, new_state, rec)
            if bad is not None:
                fail(*bad, model, state)
            state, done = new_state, done + n
            records.append(rec)
            if on_chunk is not None:
                on_chunk(model, state, rec)
            if next_snap is not None and done >= next_snap:
                snapshots.append(snapshot_of(state, params))
                next_snap += snapshot_every
            bar.update(done)
    finally:
        bar.close()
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
