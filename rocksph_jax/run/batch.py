"""Many runs of one particle layout: a batch of `Params` through one compile.

Runs whose `Model`, particles (reference positions and edge weights) and step count are the
same differ only in `Params` (cohesion, softening threshold, Weibull k and m, friction angle,
platen friction, ...). `group_setups` finds those groups; `run_batch` runs one group in host
chunks, in one of two ways:

* `mode="vmap"`: `jax.vmap(simulate, in_axes=(None, 0, 0, None))` over stacked Params and a
  batched state: ONE compiled program advances every member; with more than one device the
  batch axis is sharded over them (`jax.sharding.NamedSharding`, members padded to a multiple
  of the device count). `simulate`'s neighbour-rebuild `lax.cond` becomes a `select` under
  `vmap` (both branches computed every step), and batched gathers are slower than unbatched
  ones on CPU: measured in `benchmarks/batch.py` and docs/studies.md. On one CPU the batch is
  *slower* than running the members one after another.
* `mode="loop"`: the members one after another through the same jitted `simulate` (one compile
  too: the compile key is the Model and the chunk length, shared by the group).
* `mode="auto"` (default): `vmap` on an accelerator (GPU/TPU), `loop` on CPU.

Both give the same curves (float64: to round-off; tested) and run through the one chunk loop
(`rocksph_jax.run.chunks.chunk_loop`): after each chunk, per member, a neighbour, cell or
ghost-band overflow grows the capacities for the whole group and reruns the chunk (with the
retry limit), and the guards (non-finite, speed, domain) stop a member with the guard's message
recorded in its result while the others go on. The host also notes the first failed particle
(`fail_mode > 0`, so the crack initiation stress is known to one chunk) and platen-friction
diagnostics (`platen_friction_check`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from collections.abc import Callable, Sequence
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from rocksph_jax.case.config import Setup
from rocksph_jax.run import chunks, records
from rocksph_jax.run.diagnostics import platen_friction_check
from rocksph_jax.sph.integrate import initial_state
from rocksph_jax.sph.materials.flaws import flaw_log_draws
from rocksph_jax.sph.state import Model, Params, State

__all__ = [
    "BatchMode",
    "MemberResult",
    "layout_key",
    "group_setups",
    "stack_params",
    "resolve_mode",
    "run_batch",
]

BatchMode = Literal["auto", "vmap", "loop"]


@dataclasses.dataclass
class MemberResult:
    """One member of a batch after its run.

    `curve`: the I/O curve (compression positive, MPa; `records.record_to_curve`).
    `first_failure_steps`: (start, end) step of the host chunk in which the first particle
    failed (fail_mode > 0), or None if none failed. `chunk_stats`: one dict per chunk (step,
    failed-particle counts, platen friction diagnostics). `error`: None, or why the member
    stopped early (its curve and state are then those of its last good chunk).
    """

    index: int
    model: Model
    params: Params
    state: State
    curve: dict[str, np.ndarray]
    snapshots: list[dict]
    first_failure_steps: tuple[int, int] | None
    chunk_stats: list[dict]
    error: str | None
    wall_s: float
    mode: str

    @property
    def ok(self) -> bool:
        return self.error is None


def layout_key(setup: Setup) -> tuple:
    """Hashable key of what one compile fixes: Model, particle layout, steps, chunk length."""
    p = setup.particles
    digest = hashlib.sha1()
    for a in (p.X0, p.edge_weight):
        digest.update(np.ascontiguousarray(a).tobytes())
    return (setup.model, digest.hexdigest(), int(setup.n_steps), int(setup.chunk_steps))


def group_setups(setups: Sequence[Setup]) -> list[list[int]]:
    """Indices of `setups` grouped by `layout_key`, in order of first appearance."""
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(setups):
        groups.setdefault(layout_key(s), []).append(i)
    return list(groups.values())


def stack_params(params: Sequence[Params]) -> Params:
    """One Params whose leaves have a leading batch axis (len(params),)."""
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *params)


def resolve_mode(mode: str) -> str:
    """'auto' -> 'vmap' on an accelerator, 'loop' on CPU (where vmap is slower; see module)."""
    if mode not in ("auto", "vmap", "loop"):
        raise ValueError(f"batch mode = {mode!r}: allowed 'auto', 'vmap', 'loop'")
    if mode == "auto":
        return "loop" if jax.default_backend() == "cpu" else "vmap"
    return mode


# ---- per-chunk host checks ----------------------------------------------------------------


def _chunk_stats(model: Model, params: Params, state: State) -> dict:
    fm = np.asarray(state.fail_mode)
    out = {"step": int(state.step), "n_tensile": int(np.sum(fm == 1)),
           "n_shear": int(np.sum(fm == 2))}
    out.update(platen_friction_check(model, params, state))
    return out


def _snap_every(n_steps: int, every: int, snapshots: int) -> int | None:
    if snapshots <= 0:
        return None
    return max(every, (n_steps // snapshots) // every * every)


class _Member:
    """Host-side bookkeeping of one member during a batch."""

    def __init__(self, index: int, setup: Setup, snapshots: int):
        self.index, self.setup = index, setup
        self.records: list = []
        self.snaps: list[dict] = []
        self.stats: list[dict] = []
        self.first: tuple[int, int] | None = None
        self.error: str | None = None
        self.snap_every = _snap_every(setup.n_steps, setup.model.record_every, snapshots)
        self.wall = 0.0

    def after_chunk(self, model: Model, state: State, rec, start_step: int) -> None:
        p = self.setup.params
        self.records.append(jax.tree_util.tree_map(np.asarray, rec))
        st = _chunk_stats(model, p, state)
        self.stats.append(st)
        if self.first is None and st["n_tensile"] + st["n_shear"] > 0:
            self.first = (start_step, int(state.step))
        step = int(state.step)
        if self.snap_every and step % self.snap_every < self.setup.chunk_steps:
            self.snaps.append(records.snapshot_of(state, p))

    def result(self, model: Model, state: State, mode: str) -> MemberResult:
        if not self.snaps or self.snaps[-1]["step"] != int(state.step):
            self.snaps.append(records.snapshot_of(state, self.setup.params))
        if self.records:
            rec = jax.tree_util.tree_map(lambda *a: np.concatenate(a), *self.records)
            curve = records.record_to_curve(model, rec)
        else:
            curve = records.record_to_curve(model, _empty_record(model))
        return MemberResult(self.index, model, self.setup.params, state, curve, self.snaps,
                            self.first, self.stats, self.error, self.wall, mode)


def _empty_record(model: Model):
    from rocksph_jax.sph.integrate import Record

    z = np.zeros(0)
    return Record(*([z] * (len(dataclasses.fields(Record)) - 1)), np.zeros(0, bool))


def _check_group(setups: Sequence[Setup]) -> None:
    keys = {layout_key(s) for s in setups}
    if len(keys) != 1:
        raise ValueError(
            "run_batch: the setups do not share one layout (Model, particles, step count, chunk "
            "length); split them with group_setups first"
        )


def run_batch(
    setups: Sequence[Setup],
    *,
    mode: BatchMode = "auto",
    snapshots: int = 6,
    on_progress: Callable[[int], None] | None = None,
    on_result: Callable[[int, MemberResult], None] | None = None,
) -> list[MemberResult]:
    """Run every setup of one layout group from rest; returns one MemberResult per setup.

    `on_progress(steps)` is called after each chunk with the member-steps just completed (for a
    study-wide progress bar); `on_result(i, result)` as soon as member i is finished (in loop
    mode after each member, in vmap mode for all at the end). `snapshots`: particle snapshots
    kept per member (plus the last).
    """
    if not setups:
        return []
    _check_group(setups)
    mode = resolve_mode(mode)
    members = [_Member(i, s, snapshots) for i, s in enumerate(setups)]
    if mode == "loop":
        results = []
        for m in members:
            results.append(_run_one(m, on_progress))
            if on_result is not None:
                on_result(m.index, results[-1])
        return results
    results = _run_vmap(members, on_progress)
    if on_result is not None:
        for r in results:
            on_result(r.index, r)
    return results


def _run_one(m: _Member, on_progress) -> MemberResult:
    s = m.setup
    state = initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight,
                          seed=s.seed)
    last = {"model": s.model, "state": state, "start": 0}
    t0 = time.perf_counter()

    def on_chunk(model, st, rec):
        m.after_chunk(model, st, rec, last["start"])
        if on_progress is not None:
            on_progress(int(st.step) - last["start"])
        last.update(model=model, state=st, start=int(st.step))

    try:
        chunks.run_chunked(s.model, s.params, state, s.n_steps, chunk_steps=s.chunk_steps,
                           progress=False, on_chunk=on_chunk)
    except chunks.SimulationError as err:
        m.error = str(err)
        if on_progress is not None:
            on_progress(s.n_steps - last["start"])
    m.wall = time.perf_counter() - t0
    return m.result(last["model"], last["state"], "loop")


# ---- the vmapped path -----------------------------------------------------------------------

def _take(tree, i: int):
    return jax.tree_util.tree_map(lambda a: a[i], tree)


def _shard(tree, n_dev: int):
    """Place the leading (batch) axis of every leaf across the devices."""
    if n_dev <= 1:
        return tree
    mesh = jax.sharding.Mesh(np.array(jax.devices()), ("batch",))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
    return jax.device_put(tree, sharding)


def _run_vmap(members: list[_Member], on_progress) -> list[MemberResult]:
    s0 = members[0].setup
    model, n_steps, chunk = s0.model, s0.n_steps, s0.chunk_steps
    n_dev = jax.device_count()
    b = len(members)
    b_pad = n_dev * math.ceil(b / n_dev) if n_dev > 1 else b
    plist = [m.setup.params for m in members] + [members[-1].setup.params] * (b_pad - b)
    params = _shard(stack_params(plist), n_dev)
    one = initial_state(model, s0.params, s0.particles.X0, s0.particles.edge_weight)
    state = jax.tree_util.tree_map(lambda a: jnp.stack([a] * b_pad), one)
    seeds = [m.setup.seed for m in members] + [members[-1].setup.seed] * (b_pad - b)
    draws = np.stack([flaw_log_draws(one.n, sd) for sd in seeds])  # each member its own seed
    state = _shard(state.replace(flaw_log_draw=jnp.asarray(draws, one.flaw_log_draw.dtype)),
                   n_dev)
    alive = np.ones(b_pad, bool)
    alive[b:] = False  # padding members are never reported
    t0 = time.perf_counter()
    stopped: dict[int, int] = {}  # member -> step of its last good state

    def on_stop(i: int, err: chunks.SimulationError) -> None:
        members[i].error = str(err)
        stopped[i] = int(err.last_good_step)

    def on_chunk(model, st, rec, start):
        n = len(rec.time_s[0]) * model.record_every
        for i in range(b):
            if i not in stopped:
                members[i].after_chunk(model, _take(st, i), _take(rec, i), start)
        if on_progress is not None:
            on_progress(n * b)

    model, state, done, _ = chunks.chunk_loop(
        model, params, state, n_steps, chunk_steps=chunk, stepper=chunks.batch_stepper(b_pad),
        alive=alive, on_chunk=on_chunk, on_stop=on_stop)
    wall = (time.perf_counter() - t0) / b
    results = []
    for i, m in enumerate(members):
        m.wall = wall
        results.append(m.result(model, _take(state, i), "vmap"))
    if done < n_steps and on_progress is not None:
        on_progress((n_steps - done) * b)
    return results
