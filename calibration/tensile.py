"""Grady-Kipp tensile strength at a strain rate: the identifiable form of (log10 k, m).

The code's damage law (rocksph_jax.materials.grady_kipp) is

    d D^(1/3) / dt = (c_g / 3) alpha^(1/3) eps^(m/3),  alpha = 8 pi k (m+3)^2 / ((m+1)(m+2)),

eps the local tensile strain sigma_1(matrix) / E. Loaded at a constant local strain rate
eps' (eps = eps' t), D = c_g^3 alpha eps'^m t^(m+3) / (m+3)^3 and the carried stress is
sigma = E eps' t (1 - D). d sigma / dt = E eps' (1 - D - t dD/dt) = E eps' (1 - (m+4) D) = 0 at
D* = 1 / (m+4), i.e. at

    t*^(m+3) = (m+3)^3 / ((m+4) c_g^3 alpha eps'^m),

so the tensile strength (peak carried stress) at the local strain rate eps' is

    sigma_t = E eps' t* (m+3) / (m+4)  ~  eps'^(3 / (m+3)) alpha^(-1 / (m+3)).

One compression curve at one rate sees sigma_t (the stress at which tensile damage grows) much
better than k and m separately: log10 k and m are correlated ~ +1 at fixed sigma_t. Fitting
(sigma_t at the run's rate, m) instead, log10 k follows exactly from the inverse

    ln alpha = 3 ln(m+3) - ln(m+4) - 3 ln c_g - m ln eps' - (m+3) ln t*,
    t* = sigma_t (m+4) / (E eps' (m+3)).

The reference rate is the run's axial strain rate `platen_speed / height` (1/s); a plane-strain
point pulled at axial rate a with a free lateral face has local rate a / (1 - nu^2) (its axial
stress is E / (1 - nu^2) eps). Everything is jnp-traceable (SI units: Pa, 1/s, m/s).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from rocksph_jax.sph.materials.grady_kipp import crack_speed, gk_log_alpha
from rocksph_jax.sph.state import Model, Params

__all__ = ["FIELD", "strength_pa", "log10_k", "reference_rate", "params_strength_pa",
           "apply_strength"]

FIELD = "tensile_strength_pa"  # the pseudo Params field of the `tensile_strength_MPa` spec
_LN10 = math.log(10.0)


def _log_t_star(log_alpha, m, log_cg, log_rate):
    return (3.0 * jnp.log(m + 3.0) - jnp.log(m + 4.0) - 3.0 * log_cg - log_alpha
            - m * log_rate) / (m + 3.0)


def strength_pa(log10_k: jax.Array, m: jax.Array, youngs_pa: jax.Array, crack_speed_m_s: jax.Array,
                rate_1_s: jax.Array) -> jax.Array:
    """Tensile strength sigma_t (Pa) at local tensile strain rate `rate_1_s` (module doc)."""
    lt = _log_t_star(gk_log_alpha(log10_k, m), m, jnp.log(crack_speed_m_s), jnp.log(rate_1_s))
    return youngs_pa * rate_1_s * jnp.exp(lt) * (m + 3.0) / (m + 4.0)


def log10_k(strength: jax.Array, m: jax.Array, youngs_pa: jax.Array, crack_speed_m_s: jax.Array,
            rate_1_s: jax.Array) -> jax.Array:
    """log10(k / m^-3) that gives tensile strength `strength` (Pa) at `rate_1_s` with m: the
    exact inverse of `strength_pa`."""
    log_t = jnp.log(strength * (m + 4.0) / (youngs_pa * rate_1_s * (m + 3.0)))
    log_alpha = (3.0 * jnp.log(m + 3.0) - jnp.log(m + 4.0) - 3.0 * jnp.log(crack_speed_m_s)
                 - m * jnp.log(rate_1_s) - (m + 3.0) * log_t)
    return (log_alpha - math.log(8.0 * math.pi) - 2.0 * jnp.log(m + 3.0) + jnp.log(m + 1.0)
            + jnp.log(m + 2.0)) / _LN10


def reference_rate(model: Model, params: Params) -> jax.Array:
    """The run's axial strain rate platen_speed / height (1/s): the rate of `sigma_t`."""
    return params.platen_speed_m_s / model.height_m


def _rate(model: Model, params: Params, rate_1_s) -> jax.Array:
    own = reference_rate(model, params)
    if rate_1_s is None:
        return own
    return jnp.where(rate_1_s > 0, rate_1_s, own)


def params_strength_pa(model: Model, params: Params, rate_1_s=None) -> jax.Array:
    """sigma_t (Pa) of `params` at `rate_1_s` (1/s; None or 0: the run's rate)."""
    return strength_pa(params.weibull_log10_k, params.weibull_m, params.youngs_modulus_pa,
                       crack_speed(params), _rate(model, params, rate_1_s))


def apply_strength(model: Model, params: Params, strength: jax.Array, rate_1_s=None) -> Params:
    """`params` with weibull_log10_k set so that sigma_t at `rate_1_s` (1/s; None or 0: the
    run's rate) is `strength` (Pa) with the m already in `params` (traceable)."""
    lk = log10_k(strength, params.weibull_m, params.youngs_modulus_pa, crack_speed(params),
                 _rate(model, params, rate_1_s))
    return params.replace(weibull_log10_k=jnp.asarray(lk, params.weibull_log10_k.dtype))
