"""Per-chunk diagnostics of a run's state (host side): the direction and size of the platen
friction on the particles touching a platen. Used by the batch runner for every study point
(the friction columns of a study's summary)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rocksph_jax.sph import contact
from rocksph_jax.sph.state import Model, Params, State

__all__ = ["platen_friction_check"]

_platen_forces = jax.jit(contact.platen_forces, static_argnums=0)


@jax.jit
def _sign_stats(fx, fy, vx, x, ux, centre, v_eps):
    contact_ = fy != 0
    slip = contact_ & (jnp.abs(vx) > v_eps) & (fx != 0)
    side = jnp.sign(x - centre)
    n_slip = jnp.sum(slip)
    opposes = jnp.where(n_slip > 0, jnp.sum(slip & (fx * vx < 0)) / jnp.maximum(n_slip, 1),
                        jnp.nan)
    fabs = jnp.sum(jnp.where(contact_, jnp.abs(fx), 0.0))
    inward = jnp.where(fabs > 0, -jnp.sum(jnp.where(contact_, fx * side, 0.0))
                       / jnp.maximum(fabs, 1e-30), jnp.nan)
    outward_u = jnp.sum(jnp.where(contact_, ux * side, 0.0)) / jnp.maximum(jnp.sum(contact_), 1)
    mobilised = fabs / jnp.maximum(jnp.sum(jnp.where(contact_, jnp.abs(fy), 0.0)), 1e-30)
    return n_slip, opposes, inward, outward_u, mobilised


def platen_friction_check(model: Model, params: Params, state: State) -> dict[str, float]:
    """Direction of the platen friction on the particles touching a platen, at this state.

    Returns `friction_opposes_slip` (fraction of sliding contact particles, |v_x| > the slip
    velocity scale, whose friction force points against their lateral velocity; 1 = Coulomb
    friction as it must be), `friction_inward` (-sum f_x sign(x - W/2) / sum |f_x| over the
    contact particles: +1 = all friction points to the specimen's centre line, i.e. it resists
    the lateral expansion and confines the ends; -1 = it pushes them apart), `contact_outward_mm`
    (mean u_x sign(x - W/2) of the contact particles, mm: > 0 = the ends widen), and
    `friction_mobilised` (sum |f_t| / sum |f_n| over them: <= mu; = mu at full sliding).
    """
    if not (model.platens and model.friction):
        return {}
    t = state.step.astype(params.dt_s.dtype) * params.dt_s
    pf = _platen_forces(model, params, state.positions, state.v, state.mass_kg_m, t)
    n_slip, opp, inward, outward, mob = _sign_stats(
        pf.force[:, 0], pf.force[:, 1], state.v[:, 0], state.positions[:, 0], state.u[:, 0],
        0.5 * model.width_m, model.friction_slip_velocity_m_s,
    )
    return {
        "friction_sliding_particles": int(n_slip),
        "friction_opposes_slip": float(opp),
        "friction_inward": float(inward),
        "contact_outward_mm": float(outward) * 1e3,
        "friction_mobilised": float(mob),
    }
