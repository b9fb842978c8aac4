"""Per-chunk diagnostics of a run's state (host side): the direction and size of the platen
friction on the particles touching a platen. Used by the batch runner for every study point
(the friction columns of a study's summary)."""

from __future__ import annotations

import jax.numpy as jnp

from rocksph_jax.sph import integrate
from rocksph_jax.sph.compile_options import jit
from rocksph_jax.sph.state import Model, Params, State

__all__ = ["platen_friction_check"]

_step = jit(integrate.step, static_argnums=0)


@jit
def _sign_stats(ft, normal, vx, x, ux, centre, v_eps):
    contact_ = ft != 0
    slip = contact_ & (jnp.abs(vx) > v_eps)
    side = jnp.sign(x - centre)
    n_slip = jnp.sum(slip)
    opposes = jnp.where(n_slip > 0, jnp.sum(slip & (ft * vx < 0)) / jnp.maximum(n_slip, 1),
                        jnp.nan)
    fabs = jnp.sum(jnp.abs(ft))
    inward = jnp.where(fabs > 0, -jnp.sum(ft * side) / jnp.maximum(fabs, 1e-30), jnp.nan)
    outward_u = jnp.sum(jnp.where(contact_, ux * side, 0.0)) / jnp.maximum(jnp.sum(contact_), 1)
    mobilised = fabs / jnp.maximum(normal, 1e-30)
    return n_slip, opposes, inward, outward_u, mobilised


def platen_friction_check(model: Model, params: Params, state: State) -> dict[str, float]:
    """Direction of the platen friction on the particles touching a platen, at this state.

    The friction force of each particle (N/m) is that of the next step: the step taken with the
    run's mu minus the step taken with mu = 0 (mass times the difference of the accelerations);
    its slip velocity is the one the friction acts on (half-step velocity plus XSPH drift).
    Returns `friction_opposes_slip` (fraction of sliding contact particles, |v_slip| > the slip
    velocity scale, whose friction force points against their slip; 1 = Coulomb friction as it
    must be; nan when every contact particle sticks), `friction_inward` (-sum f_x sign(x - W/2) /
    sum |f_x| over the particles with friction: +1 = all friction points to the specimen's centre
    line, i.e. it resists the lateral expansion and confines the ends; -1 = it pushes them
    apart), `contact_outward_mm` (mean u_x sign(x - W/2) of those particles, mm: > 0 = the ends
    widen), and `friction_mobilised` (sum |f_t| / the sum of the two normal reactions: <= mu;
    = mu at full sliding).
    """
    if not (model.platens and model.friction):
        return {}
    on, (top_n, bottom_n, _) = _step(model, params, state)
    off, _ = _step(model, params.replace(platen_friction=jnp.zeros_like(params.platen_friction)),
                   state)
    ft = state.mass_kg_m * (on.acc[:, 0] - off.acc[:, 0])
    v_slip = state.v[:, 0] + 0.5 * params.dt_s * state.acc[:, 0] + on.xsph_dv[:, 0]
    n_slip, opp, inward, outward, mob = _sign_stats(
        ft, top_n + bottom_n, v_slip, state.positions[:, 0], state.u[:, 0],
        0.5 * model.width_m, model.friction_slip_velocity_m_s,
    )
    return {
        "friction_sliding_particles": int(n_slip),
        "friction_opposes_slip": float(opp),
        "friction_inward": float(inward),
        "contact_outward_mm": float(outward) * 1e3,
        "friction_mobilised": float(mob),
    }
