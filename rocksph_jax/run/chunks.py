"""The one chunk loop of every run: `simulate` in host chunks with capacity growth, guards,
a retry limit and signal handling, for a single run (`run_chunked`) or a vmapped batch
(`chunk_loop` with `batch_stepper`, used by `rocksph_jax.run.batch`).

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
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rocksph_jax.run.records import snapshot_of
from rocksph_jax.run.signals import Interrupted, Progress, interrupts
from rocksph_jax.sph.compile_options import jit
from rocksph_jax.sph.contact import ghost_band_capacity
from rocksph_jax.sph.integrate import (
    Record,
    rebuild_neighbours,
    rebuild_neighbours_compiled,
    simulate_upto,
)
from rocksph_jax.sph.state import Model, Params, State

__all__ = [
    "Interrupted",
    "interrupts",
    "SimulationError",
    "capacity_limits",
    "SPEED_LIMIT_OVER_CL",
    "DOMAIN_MARGIN",
    "MAX_CAPACITY_FACTOR",
    "RunOutput",
    "run_chunked",
    "Stepper",
    "SINGLE",
    "batch_stepper",
    "chunk_loop",
    "grow_capacity",
    "Progress",
]


SPEED_LIMIT_OVER_CL = 1.0  # max particle speed, in units of the P-wave speed c_l
DOMAIN_MARGIN = 1.0  # how far outside the specimen box a particle may go, x max(width, height)
MAX_CAPACITY_FACTOR = 8.0  # neighbour / cell capacity limit, x the lattice count
# Free slots a grown neighbour table gets over the largest count found: crowding past the
# lattice count is a few crushed particles (4 of 19,906 at dx 0.5 mm, max 25 of K 24), and the
# pair passes cost in proportion to K, so the table grows by a few slots (each growth reruns a
# chunk and compiles once more), not by a fraction of itself.
GROWTH_SLOTS = 3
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


# One compiled function per run: every chunk has the shape of `chunk_steps` steps, the last
# (shorter) one runs its first n_active steps only (`simulate_upto`).
_jit_simulate = jit(simulate_upto, static_argnums=(0, 3))
_vmapped = jit(jax.vmap(simulate_upto, in_axes=(None, 0, 0, None, None)),
                   static_argnums=(0, 3))
_vrebuild = jit(jax.vmap(rebuild_neighbours, in_axes=(None, 0, 0)), static_argnums=0)


def grow_capacity(model: Model, state: State) -> Model:
    """Capacities large enough for what the last builds reported (the neighbour table with
    `GROWTH_SLOTS` free slots over the largest count, rounded up to a multiple of 4; the cells
    with 4), and a cell grid that covers every particle (particles beyond the grid are clamped
    into its border cells, where they crowd)."""
    nb = state.nbrs
    return _grown(model, int(nb.max_count), int(nb.max_cell_count),
                  _outside_distance(model, state),
                  _ghost_overflow(model, nb.overflow, nb.max_count, nb.max_cell_count))


def _ghost_overflow(model: Model, overflow, max_count, max_cell_count) -> bool:
    """True where a build overflowed with the neighbour and cell capacities sufficient: the
    ghost-platen band is what overflowed (any member of a batch)."""
    over = np.atleast_1d(np.asarray(overflow, bool))
    fits = ((np.atleast_1d(np.asarray(max_count)) <= model.neighbour_capacity)
            & (np.atleast_1d(np.asarray(max_cell_count)) <= model.cell_capacity))
    return bool(np.any(over & fits))


def _grown(model: Model, max_count: int, max_cell_count: int, outside_m: float,
           ghost_overflow: bool) -> Model:
    k = max(model.neighbour_capacity, 4 * math.ceil((max_count + GROWTH_SLOTS) / 4))
    c = max(model.cell_capacity, max_cell_count + 4)
    margin = model.grid_margin_m
    if np.isfinite(outside_m) and outside_m > max(margin, 2 * model.cutoff_m):
        margin = min(1.25 * outside_m + model.cutoff_m,
                     DOMAIN_MARGIN * max(model.width_m, model.height_m) + model.cutoff_m)
    ghost = model.ghost_capacity
    if ghost_overflow:
        ghost = 2 * (ghost or ghost_band_capacity(model))
    return model.replace(neighbour_capacity=k, cell_capacity=c, grid_margin_m=float(margin),
                         ghost_capacity=ghost)


def capacity_limits(model: Model) -> tuple[int, int]:
    """(neighbour, cell) capacities beyond which the chunk loop gives up: `MAX_CAPACITY_FACTOR` x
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
    nbrs = rebuild_neighbours_compiled(model, state.X0, state.u)
    nbrs = dataclasses.replace(nbrs, n_builds=state.nbrs.n_builds + 1)
    return state.replace(nbrs=nbrs)


def _vwith_capacity(model: Model, state: State) -> State:
    nbrs = _vrebuild(model, state.X0, state.u)
    nbrs = dataclasses.replace(nbrs, n_builds=state.nbrs.n_builds + 1)
    return state.replace(nbrs=nbrs)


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


@dataclasses.dataclass(frozen=True)
class Stepper:
    """How the chunk loop advances and inspects the state: one run, or a vmapped batch whose
    leaves carry a leading member axis of length `size`."""

    # (model, params, state, shape_steps, n_active) -> (state, Record of shape_steps rows)
    advance: Callable[[Model, Params, State, int, int], tuple[State, Record]]
    rebuild: Callable[[Model, State], State]  # fresh neighbour list at the model's capacities
    take: Callable[[Any, int], Any]  # member i of a state / record / params tree
    keep: Callable[[np.ndarray, State, State], State]  # new where alive, else old
    size: int
    record_axis: int = 0  # the axis of a Record leaf that counts records


def _take(tree, i: int):
    return jax.tree_util.tree_map(lambda a: a[i], tree)


def _keep_alive(alive: np.ndarray, new: State, old: State) -> State:
    keep = jnp.asarray(alive)
    return jax.tree_util.tree_map(
        lambda a, b: jnp.where(keep.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), new, old)


SINGLE = Stepper(_jit_simulate, _with_capacity, lambda tree, i: tree,
                 lambda alive, new, old: new, 1)


def batch_stepper(size: int) -> Stepper:
    """The stepper of a vmapped batch of `size` members (stacked Params and State)."""
    return Stepper(_vmapped, _vwith_capacity, _take, _keep_alive, size, record_axis=1)


def chunk_loop(
    model: Model,
    params: Params,
    state: State,
    n_steps: int,
    *,
    chunk_steps: int,
    stepper: Stepper = SINGLE,
    alive: np.ndarray | None = None,
    on_chunk: Callable[[Model, State, Record, int], None] | None = None,
    on_stop: Callable[[int, SimulationError], None] | None = None,
) -> tuple[Model, State, int, int]:
    """THE chunk loop of every run, single or batched: advance `n_steps` in chunks of
    `chunk_steps` (both multiples of model.record_every).

    After each chunk: a neighbour, cell or ghost-band overflow of any live member grows the
    capacities (and the grid margin) for all and reruns the chunk, at most
    `MAX_RETRIES_PER_CHUNK` times and never beyond `capacity_limits`; then every live member's
    guards (non-finite, speed, domain) are checked. A member that trips a guard or cannot grow
    is handed to `on_stop(i, error)` (a single run raises there) and keeps its last good state;
    the others go on. `on_chunk(model, state, rec, start_step)` sees each good chunk (`rec`
    numpy). Returns (model, state, steps done, chunk reruns).
    """
    rec_every = model.record_every
    if chunk_steps % rec_every or n_steps % rec_every:
        raise ValueError(
            f"n_steps ({n_steps}) and numerics.chunk_steps ({chunk_steps}) must be multiples "
            f"of numerics.record_every ({rec_every})"
        )
    alive = np.ones(stepper.size, bool) if alive is None else np.array(alive, bool)
    k_limit, c_limit = capacity_limits(model)
    take = stepper.take

    def stop(i: int, kind, message, step, t, particle, model, good: State) -> None:
        alive[i] = False
        err = SimulationError(message, kind=kind, step=step, time_s=t, particle=particle,
                              last_good_step=int(good.step), state=good, model=model)
        if on_stop is None:
            raise err
        on_stop(int(i), err)

    def grow(model: Model, state: State, reported: State, tries: int) -> Model:
        """Enlarged model for the live members whose build in `reported` overflowed."""
        nb = reported.nbrs
        over = np.atleast_1d(np.asarray(nb.overflow, bool)) & alive
        counts = np.atleast_1d(np.asarray(nb.max_count))
        cells = np.atleast_1d(np.asarray(nb.max_cell_count))
        for i in np.nonzero(over)[0]:
            need_k, need_c = int(counts[i]), int(cells[i])
            if need_k > k_limit or need_c > c_limit or tries >= MAX_RETRIES_PER_CHUNK:
                good = take(state, i)
                step = int(good.step)
                t = step * float(take(params, i).dt_s)
                stop(i, "capacity",
                     f"neighbour overflow not recoverable at step {step} (t = {t:.6e} s):"
                     f" neighbour capacity needed {need_k} (limit {k_limit}, in use "
                     f"{model.neighbour_capacity}), cell capacity needed {need_c} (limit "
                     f"{c_limit}, in use {model.cell_capacity}), ghost capacity in use "
                     f"{model.ghost_capacity} after {tries} retries; particles are crowding "
                     f"(a collapse or blow-up); set numerics.neighbour_capacity = "
                     f"{4 * math.ceil(need_k / 4)} to force it; last good state is step {step}",
                     step, t, -1, model, good)
        over &= alive
        if not over.any():
            return model
        outside = max(_outside_distance(model, take(reported, i)) for i in np.nonzero(alive)[0])
        new = _grown(model, int(counts[over].max()), int(cells[over].max()), outside,
                     _ghost_overflow(model, over, counts, cells))
        return new.replace(
            neighbour_capacity=min(new.neighbour_capacity, max(k_limit, int(counts[over].max()))),
            cell_capacity=min(new.cell_capacity, max(c_limit, int(cells[over].max()))))

    def overflowing(s: State) -> bool:
        return bool(np.any(np.atleast_1d(np.asarray(s.nbrs.overflow, bool)) & alive))

    done = retries = tries = 0
    with interrupts() as pending:
        while overflowing(state):
            model = grow(model, state, state, tries)
            state, tries = stepper.rebuild(model, state), tries + 1
        shape_steps = min(chunk_steps, n_steps)
        while done < n_steps and alive.any():
            n = min(chunk_steps, n_steps - done)
            new_state, rec = stepper.advance(model, params, state, shape_steps, n)
            if overflowing(new_state):
                model = grow(model, state, new_state, tries)
                state = stepper.rebuild(model, state)
                retries, tries = retries + 1, tries + 1
                continue
            tries = 0
            rows = (slice(None),) * stepper.record_axis + (slice(0, n // rec_every),)
            rec = jax.tree_util.tree_map(lambda a, r=rows: np.asarray(a)[r], rec)
            for i in np.nonzero(alive)[0]:
                bad = _guard_failure(model, take(params, i), take(state, i), take(new_state, i),
                                     take(rec, i))
                if bad is not None:
                    stop(i, *bad, model, take(state, i))
            state = stepper.keep(alive, new_state, state)
            if on_chunk is not None:
                on_chunk(model, state, rec, done)
            done += n
            if pending["signal"] is not None and done < n_steps:  # a finished run is finished
                raise Interrupted(f"signal {pending['signal']}")
    return model, state, done, retries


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
    """Run `n_steps` of one run in chunks of `chunk_steps` (both multiples of
    model.record_every) through `chunk_loop`.

    Raises `SimulationError` (after calling `on_failure(model, last_good_state, good_records)`)
    when a guard trips (see the module docstring).
    """
    bar = Progress(n_steps, label, progress)
    t0 = time.perf_counter()
    records, snapshots = [], []
    next_snap = [snapshot_every]

    def chunk(model, st, rec, start):
        records.append(rec)
        if on_chunk is not None:
            on_chunk(model, st, rec)
        done = start + len(rec.time_s) * model.record_every
        if next_snap[0] is not None and done >= next_snap[0]:
            snapshots.append(snapshot_of(st, params))
            next_snap[0] += snapshot_every
        strain = float(rec.top_disp_m[-1]) / model.height_m
        stress_mpa = float(rec.top_force_n_m[-1]) / model.width_m / 1e6
        bar.update(done, f"axial strain {100 * strain:.3f} %, stress {stress_mpa:.2f} MPa")

    def failed(_i, err: SimulationError):
        good = _concat(records)
        if on_failure is not None:
            on_failure(err.model, err.state, good)
        err.records = good
        raise err

    try:
        model, state, _, retries = chunk_loop(model, params, state, n_steps,
                                              chunk_steps=chunk_steps, on_chunk=chunk,
                                              on_stop=failed)
    finally:
        bar.close()
    return RunOutput(model, state, _concat(records), snapshots, time.perf_counter() - t0, retries)


def _concat(records: list[Record]) -> Record | None:
    if not records:
        return None
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *records)
