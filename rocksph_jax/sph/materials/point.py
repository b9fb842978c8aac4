"""Single material point drivers: check a parameter set without SPH.

`material_point` drives one particle along a homogeneous velocity-gradient path with
`constitutive_update` inside `lax.scan`. `uniaxial_plane_strain_point` keeps the lateral stress
sigma_xx at zero (a free lateral face) while the axial strain rate along y is prescribed, which
is the homogeneous plane-strain uniaxial test; its limit stress is `plane_strain_ucs` for the
perfectly plastic model. Everything is tension positive (a compression test has axial_rate < 0
and returns axial_stress_pa < 0), SI units.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from rocksph_jax.sph.materials.mixed import constitutive_update
from rocksph_jax.sph.state import XX, YY, Model, Params

__all__ = ["material_point", "uniaxial_plane_strain_point"]

Carry = tuple[jax.Array, jax.Array, jax.Array, jax.Array]


def _initial(params: Params, sigma0: jax.Array | None) -> Carry:
    dtype = params.cohesion_pa.dtype
    sigma = jnp.zeros((1, 4), dtype) if sigma0 is None else jnp.asarray(sigma0, dtype)[None]
    zero = jnp.zeros((1,), dtype)
    return sigma, zero, zero, jnp.zeros((1,), jnp.int32)


def _step(model: Model, params: Params, carry: Carry, grad_v: jax.Array, dt,
          flaw_log_draw: jax.Array | None = None) -> tuple:
    sigma, eps_p, dcbrt, fail = carry
    sigma, eff, eps_p, dcbrt, fail = constitutive_update(
        model, params, sigma, eps_p, dcbrt, fail, grad_v[None], dt, flaw_log_draw=flaw_log_draw
    )
    return (sigma, eps_p, dcbrt, fail), eff


def _record(carry: Carry, eff: jax.Array) -> dict:
    sigma, eps_p, dcbrt, fail = carry
    return {
        "sigma": eff[0],
        "sigma_matrix": sigma[0],
        "eps_p": eps_p[0],
        "damage": dcbrt[0] ** 3,
        "fail_mode": fail[0],
    }


@functools.partial(jax.jit, static_argnames=("model", "n_steps"))
def material_point(
    model: Model,
    params: Params,
    velocity_gradient: jax.Array,
    n_steps: int,
    dt_s: float,
    sigma0: jax.Array | None = None,
    flaw_log_draw: jax.Array | None = None,
) -> dict[str, jax.Array]:
    """Drive one material point at a constant velocity gradient (2, 2) (1/s) for n_steps of dt_s.

    Starts from sigma0 (4,) Pa (default 0), eps_p = D = 0. flaw_log_draw (1,): the point's
    flaw draw ln E (`State.flaw_log_draw`), needed with `model.heterogeneity = "weibull"`.
    Returns per step (n = n_steps):
    time (n,) s at the end of each step; sigma (n, 4) weakened stress Pa; sigma_matrix (n, 4);
    eps_p (n,); damage (n,) D; fail_mode (n,) int32; strain (n, 2, 2) = sym(grad_v) * time.
    """
    dtype = params.cohesion_pa.dtype
    grad_v = jnp.asarray(velocity_gradient, dtype)

    def body(carry, _):
        carry, eff = _step(model, params, carry, grad_v, dt_s, flaw_log_draw)
        return carry, _record(carry, eff)

    _, out = jax.lax.scan(body, _initial(params, sigma0), None, length=n_steps)
    time = dt_s * jnp.arange(1, n_steps + 1, dtype=dtype)
    rate = 0.5 * (grad_v + grad_v.T)
    return {"time": time, "strain": time[:, None, None] * rate, **out}


@functools.partial(jax.jit, static_argnames=("model", "n_steps", "newton_iters"))
def uniaxial_plane_strain_point(
    model: Model,
    params: Params,
    axial_rate: jax.Array | float,
    n_steps: int,
    dt: jax.Array | float,
    sigma0: jax.Array | None = None,
    newton_iters: int = 2,
    flaw_log_draw: jax.Array | None = None,
) -> dict[str, jax.Array]:
    """Homogeneous plane-strain uniaxial path: d eps_yy / dt = axial_rate (1/s), sigma_xx = 0.

    Each step the lateral strain rate is found by `newton_iters` Newton steps on the weakened
    sigma_xx after the update, with the consistent tangent from `jax.jvp` (the elastic value
    (K + 4G/3) dt where the tangent vanishes); the previous rate is the first guess. Returns the
    `material_point` records plus axial_strain (n,), lateral_strain (n,) and
    axial_stress_pa (n,) = sigma_yy of the weakened stress (tension positive). flaw_log_draw
    (1,) as for `material_point`.
    """
    dtype = params.cohesion_pa.dtype
    axial = jnp.asarray(axial_rate, dtype)
    stiff = (params.bulk_modulus_pa + 4.0 * params.shear_modulus_pa / 3.0) * dt

    def grad_v(lateral):
        zero = jnp.zeros((), dtype)
        return jnp.stack([jnp.stack([lateral, zero]), jnp.stack([zero, axial])])

    def body(loop, _):
        carry, lateral, lat_strain = loop

        def residual(lat):
            return _step(model, params, carry, grad_v(lat), dt, flaw_log_draw)[1][0, XX]

        for _ in range(newton_iters):
            res, slope = jax.jvp(residual, (lateral,), (jnp.ones((), dtype),))
            ok = slope > 1e-6 * stiff
            lateral = lateral - res / jnp.where(ok, slope, stiff)
        carry, eff = _step(model, params, carry, grad_v(lateral), dt, flaw_log_draw)
        lat_strain = lat_strain + dt * lateral
        return (carry, lateral, lat_strain), {**_record(carry, eff), "lateral_strain": lat_strain}

    zero = jnp.zeros((), dtype)
    init = (_initial(params, sigma0), zero, zero)
    _, out = jax.lax.scan(body, init, None, length=n_steps)
    time = dt * jnp.arange(1, n_steps + 1, dtype=dtype)
    return {
        "time": time,
        "axial_strain": axial * time,
        "axial_stress_pa": out["sigma"][:, YY],
        **out,
    }
