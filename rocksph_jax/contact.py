"""Rigid loading platens as analytic planes (paper eqs. 27-28, as resolved in DESIGN section 3).

Bottom platen: the plane y = 0, fixed. Top platen: the plane y = H - d(t), d the downward
platen displacement (`loading.platen_displacement`). A particle's gap to a plane is measured from
its centre minus the stand-off d0 = dx/2; penetration delta = max(0, -gap) (smooth twin: softplus
in units of dx). Normal force (1 - chi) 2 m delta / dt^2 along the plane normal. Friction opposes
the tangential slip velocity v_t (the platens do not move sideways):

    f_t = -min(mu |f_n|, m |v_t| / dt) * tanh(v_t / v_eps)

Coulomb with a stick limit (a force that would reverse the slip in one step is capped), with the
direction the paper's eq. 27 leaves out. Forces per unit thickness (N/m); masses kg/m.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from rocksph_jax import smooth
from rocksph_jax.loading import platen_displacement
from rocksph_jax.state import Model, Params

__all__ = ["PlatenForces", "platen_forces"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PlatenForces:
    """force (N, 2) on the particles (N/m); top_n, bottom_n: () compressive reactions (N/m);
    top_t, bottom_t: () tangential reactions (N/m) on the platens."""

    force: jax.Array
    top_n: jax.Array
    bottom_n: jax.Array
    top_t: jax.Array
    bottom_t: jax.Array


def _penetration(gap: jax.Array, dx: float, sharpness: float | None) -> jax.Array:
    return smooth.relu(-gap / dx, sharpness) * dx


def _friction(
    fn: jax.Array, vt: jax.Array, mass: jax.Array, mu: jax.Array, dt: jax.Array, model: Model
) -> jax.Array:
    stick = mass * jnp.abs(vt) / dt
    mag = smooth.minimum_nonneg(mu * fn, stick, model.sharpness)
    return -mag * jnp.tanh(vt / model.friction_slip_velocity_m_s)


@jax.named_call
def platen_forces(
    model: Model, params: Params, pos: jax.Array, v: jax.Array, mass: jax.Array, time_s: jax.Array
) -> PlatenForces:
    """Contact forces of both platens on particles at `pos` (N, 2) with velocities `v` (N, 2)."""
    dt = params.dt_s
    d0 = model.standoff_m
    y = pos[:, 1]
    top_y = model.height_m - platen_displacement(
        time_s, params.platen_speed_m_s, params.ramp_time_s
    )
    k = (1.0 - params.contact_chi) * 2.0 * mass / (dt * dt)
    fn_bot = k * _penetration(y - d0, model.dx_m, model.sharpness)
    fn_top = k * _penetration(top_y - y - d0, model.dx_m, model.sharpness)
    fx = jnp.zeros_like(y)
    if model.friction:
        ft_bot = _friction(fn_bot, v[:, 0], mass, params.platen_friction, dt, model)
        ft_top = _friction(fn_top, v[:, 0], mass, params.platen_friction, dt, model)
        fx = ft_bot + ft_top
        top_t, bottom_t = -jnp.sum(ft_top), -jnp.sum(ft_bot)
    else:
        top_t = bottom_t = jnp.zeros((), y.dtype)
    force = jnp.stack([fx, fn_bot - fn_top], axis=-1)
    return PlatenForces(force, jnp.sum(fn_top), jnp.sum(fn_bot), top_t, bottom_t)
