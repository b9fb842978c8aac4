"""Heterogeneous rock: one Weibull flaw per particle (Benz and Asphaug 1994), reparameterised.

The number of flaws per unit volume that activate at a tensile strain below eps is
n(eps) = k eps^m (k in 1/m^3). A particle of volume V holds a Poisson number of flaws with mean
k V eps^m, so its weakest flaw, the one that activates first, has

    P(eps_act <= eps) = 1 - exp(-k V eps^m)
    eps_act = (E / (k V))^(1/m),   E ~ Exp(1) drawn once per particle for the seed
    ln eps_act = (ln E - ln k - ln V) / m

The draws ln E are fixed arrays (`State.flaw_log_draw`), drawn on the host from the case's seed
(`flaw_log_draws`); the threshold is computed from them and (log10 k, m) inside the step, so
d eps_act / d(log10 k, m) is exact: the draws are reparameterised, never resampled.

Plane strain: V = dx^2 x 1 m (the particle's area times unit thickness, the thickness the
solver's masses and forces are given per). Once active (local tensile strain above eps_act),
damage grows at the crack speed c_g = 0.4 c_l over the particle radius R_s = dx / 2:

    d D^(1/3) / dt = (c_g / R_s) [eps_local > eps_act]

and stops while the strain is below the threshold. The switch is `smooth.step` of
(eps_local - eps_act) / EPS_SCALE (the Grady-Kipp strain scale, 1e-4): with the hard switch
(sharpness None) the curve does not depend on k or m between activation events; the smooth twin
gives finite, exact gradients. Shapes: N particles, (N,) arrays, strains dimensionless.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from rocksph_jax.sph import smooth
from rocksph_jax.sph.materials.grady_kipp import EPS_SCALE, crack_speed
from rocksph_jax.sph.state import Model, Params

__all__ = [
    "UNIT_THICKNESS_M",
    "flaw_log_draws",
    "particle_volume_m3",
    "log_activation_strain",
    "activation_strain",
    "damage_cbrt_rate",
    "activated_fraction",
    "point_strength_pa",
]

UNIT_THICKNESS_M = 1.0  # plane strain: a particle is a prism of area dx^2 and this length


def flaw_log_draws(n: int, seed: int) -> np.ndarray:
    """ln E (n,) float64 of n unit-exponential draws E for `seed` (numpy PCG64, host side).

    Deterministic: the same (n, seed) gives the same bits on every platform.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"material.seed = {seed!r} is out of range: allowed an integer >= 0")
    draws = np.random.default_rng(int(seed)).standard_exponential(int(n))
    return np.log(draws)


def particle_volume_m3(model: Model) -> float:
    """Particle volume V = dx^2 x unit thickness (m^3) of the lattice."""
    return model.dx_m**2 * UNIT_THICKNESS_M


def log_activation_strain(flaw_log_draw: jax.Array, params: Params, model: Model) -> jax.Array:
    """ln eps_act (N,) = (ln E - ln k - ln V) / m of each particle's weakest flaw."""
    log_k = params.weibull_log10_k * math.log(10.0)
    log_v = math.log(particle_volume_m3(model))
    return (flaw_log_draw - log_k - log_v) / params.weibull_m


def activation_strain(flaw_log_draw: jax.Array, params: Params, model: Model) -> jax.Array:
    """eps_act (N,) (dimensionless): the local tensile strain that activates the flaw."""
    return jnp.exp(log_activation_strain(flaw_log_draw, params, model))


@jax.named_call
def damage_cbrt_rate(
    eps_local: jax.Array, flaw_log_draw: jax.Array, params: Params, model: Model
) -> jax.Array:
    """d D^(1/3) / dt (1/s), (N,): c_g / R_s where eps_local > eps_act, else 0 (smooth twin)."""
    eps_act = activation_strain(flaw_log_draw, params, model)
    active = smooth.step((eps_local - eps_act) / EPS_SCALE, model.sharpness)
    return crack_speed(params) / (0.5 * model.dx_m) * active


def activated_fraction(eps: float, params: Params, model: Model) -> float:
    """Expected fraction of particles whose flaw is active at strain eps: 1 - exp(-k V eps^m)."""
    k_v = 10.0 ** float(params.weibull_log10_k) * particle_volume_m3(model)
    return float(-np.expm1(-k_v * eps ** float(params.weibull_m)))


def point_strength_pa(eps_act: jax.Array, youngs_pa: jax.Array, growth_rate_1_s: jax.Array,
                      strain_rate_1_s: jax.Array, newton_iters: int = 40) -> jax.Array:
    """Tensile strength (Pa) of one flaw particle pulled at a constant local strain rate.

    The flaw activates at t_a = eps_act / eps' (eps' = `strain_rate_1_s`, the local tensile
    strain rate); D^(1/3) = r (t - t_a) after it (r = `growth_rate_1_s` = c_g / R_s, 1/s), and
    the carried stress is E eps' t (1 - D). With x = r (t - t_a) and a = r t_a, its maximum
    lies at the root of 4 x^3 + 3 a x^2 = 1 (x in (0, 1)) and is

        sigma_t = E eps_act (1 + x / a) (1 - x^3).

    Slow loading (a >> 1): x ~ (3 a)^(-1/2), sigma_t -> E eps_act with a relative excess of
    about 2 / (3 sqrt(3) a^(3/2)) = 0.385 a^(-3/2): the strength stops depending on the rate
    (1 % at a = 11.4, i.e. below eps' ~ r eps_act / 11). Fast loading (a -> 0): the crack
    needs its growth time 1 / r and sigma_t grows like the rate. Newton from above
    (x0 = min(1, (3a)^(-1/2))) converges monotonically: the cubic is convex and increasing on
    x > 0. Array arguments broadcast.
    """
    a = growth_rate_1_s * eps_act / strain_rate_1_s
    x = jnp.minimum(1.0, jax.lax.rsqrt(3.0 * a))
    for _ in range(newton_iters):
        x = x - (4.0 * x**3 + 3.0 * a * x**2 - 1.0) / (12.0 * x**2 + 6.0 * a * x)
    return youngs_pa * eps_act * (1.0 + x / a) * (1.0 - x**3)
