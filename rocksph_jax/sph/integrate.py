"""Time integration: one pure `step`, and `simulate`, a jittable `lax.scan` driver.

Kick-drift-kick leapfrog with dt = CFL h / (c_l + max |v|) fixed per run (Params.dt_s):

    v_half = v_n + dt/2 a_n
    u_{n+1} = u_n + dt (v_half + XSPH correction)          (neighbour rebuild if needed)
    rates at x_{n+1} from v_half -> rho, stress, damage, plastic strain at n+1
    a_{n+1} = internal (eq. 15) + platen contact / m
    v_{n+1} = v_half + dt/2 a_{n+1}

With `Model.platen_boundary = "ghost"` the mirror images across the platens (contact.Ghosts,
gated by the contact state at the start of the step) join the velocity gradient, continuity,
XSPH and the momentum equation; their momentum exchange is the platen force (docs/platens.md).
The ghost pass runs over a band of particles near the platens, re-selected every step
(`Model.ghost_band`); its overflow is folded into `nbrs.overflow`.

The XSPH correction used in the drift is the one computed in the previous step's force pass
(one pair pass per step instead of two; it lags by one step, which a smoothing term tolerates).

`simulate(model, params, state, n_steps)` scans `n_steps // record_every` records of
`record_every` steps each and returns the final state and a `Record` of per-record values:
platen forces are averaged over each record interval (penalty contact rings step to step).
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from rocksph_jax.sph import contact, fused, neighbours, physics
from rocksph_jax.sph.loading import platen_displacement, platen_velocity
from rocksph_jax.sph.materials import flaws
from rocksph_jax.sph.materials.grady_kipp import local_tensile_strain
from rocksph_jax.sph.materials.mixed import constitutive_update
from rocksph_jax.sph.materials.regularisation import nonlocal_strain, smoothing_passes
from rocksph_jax.sph.state import FAIL_NONE, FAIL_SHEAR, FAIL_TENSILE, Model, Params, State

__all__ = ["Record", "step", "simulate", "simulate_upto", "initial_state", "cell_grid",
           "rebuild_neighbours", "rebuild_neighbours_compiled"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Record:
    """One row of the recorded curve per field, each of shape (n_records,) (SI, tension +
    inside; the I/O layer converts). Forces per unit thickness (N/m), energies J/m."""

    time_s: jax.Array
    top_disp_m: jax.Array
    top_force_n_m: jax.Array  # compressive reaction of the top platen, interval mean
    bottom_force_n_m: jax.Array
    top_shear_n_m: jax.Array
    lateral_strain: jax.Array  # (u_x right - u_x left edge column) / their distance, tension +
    kinetic_energy_j_m: jax.Array
    external_work_j_m: jax.Array
    max_speed_m_s: jax.Array
    tensile_failed: jax.Array  # int32: particles failed in tension first (fail_mode 1)
    shear_failed: jax.Array  # int32: particles failed in shear first (fail_mode 2)
    finite: jax.Array  # bool: every carried float finite at the record


def cell_grid(model: Model) -> neighbours.CellGrid:
    margin = max(model.grid_margin_m, 2 * model.cutoff_m)
    return neighbours.CellGrid.around_box(
        model.width_m, model.height_m, model.cutoff_m, model.cell_capacity, margin
    )


def rebuild_neighbours(model: Model, X0, u, previous=None) -> neighbours.NeighbourList:
    return neighbours.build(
        X0, u, model.cutoff_m, model.neighbour_capacity, cell_grid(model), previous,
        support_m=2.0 * model.h_m,
    )


# The builds made outside the scan (the initial table, a rebuild at grown capacities) as one
# compiled program per Model: run op by op, a process's first build compiles its ~140
# primitives one by one (~3 s at 4,972 particles, against ~0.8 s compiled).
# Plain jax.jit: strict order like the op-by-op build it replaces, and callable inside a jit.
rebuild_neighbours_compiled = jax.jit(rebuild_neighbours, static_argnums=0)


def _maybe_rebuild(model: Model, state: State, u: jax.Array) -> neighbours.NeighbourList:
    return jax.lax.cond(
        neighbours.needs_rebuild(state.nbrs, u, model.skin_m),
        lambda: rebuild_neighbours(model, state.X0, u, state.nbrs),
        lambda: state.nbrs,
    )


def _uses_ghosts(model: Model) -> bool:
    return model.platens and model.platen_boundary == "ghost"


def _ghosts(model: Model, params: Params, X0, u, nbrs, pairs, sigma, time_s):
    if not _uses_ghosts(model):
        return None
    return contact.ghost_pairs(
        model, params, X0, u, nbrs.idx, nbrs.mask, pairs.rx, sigma, time_s, model.ghost_band
    )


def _flag_ghost_overflow(nbrs: neighbours.NeighbourList, ghosts) -> neighbours.NeighbourList:
    """Fold the ghost band's overflow (more particles near the platens than its capacity) into
    the sticky neighbour overflow, so the run is flagged like a neighbour overflow."""
    if ghosts is None or ghosts.overflow is None:
        return nbrs
    return dataclasses.replace(nbrs, overflow=nbrs.overflow | ghosts.overflow)


def _forces(model: Model, params: Params, state: State, pairs, v, sigma_eff, time_s, ghosts=None,
            xsph: bool = False):
    """Total acceleration (N, 2), platen reactions and, with `xsph`, the XSPH correction
    (N, 2) of the next drift (m/s; else None) at the state's positions, from one momentum pass
    per table (`fused.momentum`). The platen friction stops the particles' drift velocity
    v + XSPH correction, with which they move along the platen."""
    mass = state.mass_kg_m
    as_w = None
    if model.artificial_stress:
        as_w = physics.artificial_stress_weight(model, params, sigma_eff, state.damage_cbrt)
    acc, acc_g, drift = fused.momentum(model, params, pairs, v, state.rho, mass, sigma_eff,
                                       as_w, params.xsph_eps if xsph else None, ghosts)
    if not model.platens:
        zero = jnp.zeros((), acc.dtype)
        return acc, (zero, zero, zero), drift
    ghost_force = ghost_top = None
    if ghosts is not None:
        ghost_force, ghost_top = mass[:, None] * acc_g, ghosts.to_particles(ghosts.top)
    slip = v if drift is None else v + drift
    pf = contact.platen_forces(
        model, params, state.positions, slip, mass, time_s, ghost_force, ghost_top,
        mass[:, None] * acc,
    )
    acc = acc + pf.force / mass[:, None]
    return acc, (pf.top_n, pf.bottom_n, pf.top_t), drift


def _damage_strain(model: Model, params: Params, state: State, pairs) -> jax.Array | None:
    """The non-local tensile strain (N,) that drives the damage, or None (local form)."""
    if not model.damage or smoothing_passes(model.damage_length_m, model.h_m) == 0:
        return None
    eps = local_tensile_strain(state.sigma, params)
    volume = state.mass_kg_m / state.rho
    return nonlocal_strain(eps, state.damage, pairs.idx, pairs.w, volume, model.h_m,
                           model.damage_length_m)


@partial(jax.named_call, name="sph_step")
def step(model: Model, params: Params, state: State):
    """Advance one time step. Returns (state, (top_n, bottom_n, top_t)) platen reactions (N/m)."""
    dt = params.dt_s
    v_half = state.v + 0.5 * dt * state.acc
    u = state.u + dt * (v_half + state.xsph_dv)
    nbrs = _maybe_rebuild(model, state, u)
    state = state.replace(u=u, nbrs=nbrs, step=state.step + 1)
    time_s = state.step.astype(dt.dtype) * dt

    pairs = physics.pair_geometry(model, state.X0, u, nbrs)
    ghosts = _ghosts(model, params, state.X0, u, nbrs, pairs, state.sigma, time_s)
    state = state.replace(nbrs=_flag_ghost_overflow(nbrs, ghosts))
    grad_v, rho_rate = fused.kinematics(
        pairs, v_half, state.mass_kg_m, state.rho, model.gradient_correction, ghosts
    )
    rho = state.rho + dt * rho_rate
    sigma, sigma_eff, eps_p, dcbrt, fail = constitutive_update(
        model, params, state.sigma, state.eps_p, state.damage_cbrt, state.fail_mode, grad_v, dt,
        _damage_strain(model, params, state, pairs), state.flaw_log_draw,
    )
    state = state.replace(rho=rho, sigma=sigma, eps_p=eps_p, damage_cbrt=dcbrt, fail_mode=fail)
    acc, reactions, xsph_dv = _forces(model, params, state, pairs, v_half, sigma_eff, time_s,
                                      ghosts, model.xsph)
    if xsph_dv is None:
        xsph_dv = state.xsph_dv
    v = v_half + 0.5 * dt * acc
    speed = platen_velocity(time_s, params.platen_speed_m_s, params.ramp_time_s)
    work = state.work_j_m + (reactions[0] * speed * dt if model.platens else 0.0)
    state = state.replace(v=v, acc=acc, xsph_dv=xsph_dv, work_j_m=work)
    return state, reactions


def _record(model: Model, params: Params, state: State, sums) -> Record:
    dt = params.dt_s
    t = state.step.astype(dt.dtype) * dt
    w = state.edge_weight / jnp.maximum(jnp.sum(state.edge_weight, axis=0), 1.0)
    right, left = w[:, 1] @ state.u[:, 0], w[:, 0] @ state.u[:, 0]
    gauge = w[:, 1] @ state.X0[:, 0] - w[:, 0] @ state.X0[:, 0]  # between edge-column centres
    v2 = jnp.sum(state.v * state.v, axis=1)
    floats = [state.u, state.v, state.sigma, state.rho]
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in floats]))
    disp = platen_displacement(t, params.platen_speed_m_s, params.ramp_time_s)
    return Record(
        time_s=t,
        top_disp_m=disp if model.platens else jnp.zeros_like(t),
        top_force_n_m=sums[0] / model.record_every,
        bottom_force_n_m=sums[1] / model.record_every,
        top_shear_n_m=sums[2] / model.record_every,
        lateral_strain=(right - left) / jnp.where(gauge > 0, gauge, model.width_m),
        kinetic_energy_j_m=0.5 * jnp.sum(state.mass_kg_m * v2),
        external_work_j_m=state.work_j_m,
        max_speed_m_s=jnp.sqrt(jnp.max(v2)),
        tensile_failed=jnp.sum(state.fail_mode == FAIL_TENSILE, dtype=jnp.int32),
        shear_failed=jnp.sum(state.fail_mode == FAIL_SHEAR, dtype=jnp.int32),
        finite=finite,
    )


def _one_record(model: Model, params: Params, n_steps: int):
    """The body of every scan over records: `record_every` steps, then one Record row
    (after checking that `n_steps` is a multiple of model.record_every)."""
    if n_steps % model.record_every:
        raise ValueError(
            f"n_steps = {n_steps} must be a multiple of numerics.record_every = "
            f"{model.record_every}"
        )

    def one_step(st, _):
        st, reactions = step(model, params, st)
        return st, jnp.stack(reactions)

    def one_record(st):
        st, reactions = jax.lax.scan(one_step, st, None, length=model.record_every)
        return st, _record(model, params, st, jnp.sum(reactions, axis=0))

    return one_record


def simulate(model: Model, params: Params, state: State, n_steps: int, *, checkpoint: bool = False):
    """Run `n_steps` (a multiple of model.record_every) steps with `lax.scan`.

    Pure and jittable (`jax.jit(simulate, static_argnums=(0, 3), static_argnames="checkpoint")`);
    differentiable w.r.t. `params`: forward mode (`jax.jacfwd`) needs memory independent of the
    step count; for reverse mode set `checkpoint=True`, which rematerialises each record's inner
    scan (`jax.checkpoint`) so only one state per record is stored, not one per step.
    Returns (final_state, Record with n_steps // record_every rows).
    """
    body = _one_record(model, params, n_steps)
    if checkpoint:
        body = jax.checkpoint(body)
    return jax.lax.scan(lambda st, _: body(st), state, None,
                        length=n_steps // model.record_every)


def simulate_upto(model: Model, params: Params, state: State, n_steps: int, n_active):
    """`simulate` over a fixed shape of `n_steps` steps of which only the first `n_active`
    (a traced integer, a multiple of model.record_every, <= n_steps) are taken.

    One compiled function serves every chunk of a run, the last and shorter one included: the
    records past `n_active` are skipped by `lax.cond` (under `vmap` with a shared `n_active`
    the predicate stays unbatched, so they are skipped there too) and hold zeros, which the
    caller drops. The taken records are those of `simulate` (the same record body).
    Returns (state after n_active steps, Record with n_steps // record_every rows).
    """
    take = _one_record(model, params, n_steps)
    n_records_active = jnp.asarray(n_active) // model.record_every
    shape = jax.eval_shape(take, state)[1]

    def skip(st):
        return st, jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), shape)

    def one_record(st, i):
        return jax.lax.cond(i < n_records_active, take, skip, st)

    return jax.lax.scan(one_record, state, jnp.arange(n_steps // model.record_every))


def initial_state(model: Model, params: Params, X0, edge_weight, v0=None, sigma0=None, *,
                  seed: int = 0) -> State:
    """State at rest (or with velocities v0 (N, 2), stresses sigma0 (N, 4)) on the lattice X0.

    `seed` (integer >= 0, the case's material.seed) fixes the particles' flaw draws
    (`flaws.flaw_log_draws`, used by heterogeneity "weibull"; drawn for every model, so a state
    has the same layout whatever the model)."""
    dt = model.jnp_dtype
    X0 = jnp.asarray(np.asarray(X0), dt)
    n = X0.shape[0]
    u = jnp.zeros_like(X0)
    rho = jnp.full((n,), params.density_kg_m3, dt)
    mass = rho * model.dx_m**2
    v = jnp.zeros_like(X0) if v0 is None else jnp.asarray(v0, dt)
    sigma = jnp.zeros((n, 4), dt) if sigma0 is None else jnp.asarray(sigma0, dt)
    state = State(
        X0=X0,
        u=u,
        v=v,
        acc=jnp.zeros_like(X0),
        xsph_dv=jnp.zeros_like(X0),
        rho=rho,
        sigma=sigma,
        eps_p=jnp.zeros((n,), dt),
        damage_cbrt=jnp.zeros((n,), dt),
        fail_mode=jnp.full((n,), FAIL_NONE, jnp.int32),
        flaw_log_draw=jnp.asarray(flaws.flaw_log_draws(n, seed), dt),
        mass_kg_m=mass,
        edge_weight=jnp.asarray(np.asarray(edge_weight), dt),
        nbrs=rebuild_neighbours_compiled(model, X0, u),
        step=jnp.zeros((), jnp.int32),
        work_j_m=jnp.zeros((), dt),
    )
    if sigma0 is not None:  # acceleration of a pre-stressed state
        pairs = physics.pair_geometry(model, X0, u, state.nbrs)
        t0 = jnp.zeros((), dt)
        ghosts = _ghosts(model, params, X0, u, state.nbrs, pairs, sigma, t0)
        state = state.replace(nbrs=_flag_ghost_overflow(state.nbrs, ghosts))
        acc, _, _ = _forces(model, params, state, pairs, v, sigma, t0, ghosts)
        state = state.replace(acc=acc)
    return state
