"""Grady-Kipp tensile damage (eqs. 23-25), integrated as D^(1/3).

    d D^(1/3) / dt = (1/3) c_g alpha^(1/3) eps^(m/3),  alpha = 8 pi k (m+3)^2 / ((m+1)(m+2))

k (1/m^3) is carried as log10 k and alpha is handled in log space: k spans tens of orders of
magnitude and alpha^(1/3) = exp(ln(alpha) / 3) does not overflow float32. c_g = 0.4 c_l (m/s),
c_l = sqrt((K + 4G/3) / rho). eps is the local tensile strain (dimensionless): the positive part
eps_+ is the switch; its smooth twin is EPS_SCALE * relu(eps / EPS_SCALE) (natural scale 1e-4, a
typical rock tensile failure strain).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from rocksph_jax.sph import smooth
from rocksph_jax.sph.materials.elastic import max_principal
from rocksph_jax.sph.state import Params

__all__ = [
    "EPS_SCALE",
    "gk_log_alpha",
    "gk_alpha",
    "crack_speed",
    "damage_cbrt_rate",
    "local_tensile_strain",
    "failure_time",
]

EPS_SCALE = 1e-4  # natural strain scale of the smooth eps_+ switch (dimensionless)
_TINY_EPS = 1e-30  # strain below which the rate is exactly zero (safe log)


def gk_log_alpha(log10_k: jax.Array, m: jax.Array) -> jax.Array:
    """ln(alpha) of eq. 25, alpha in 1/m^3; log10_k = log10(k / (1/m^3))."""
    return (
        math.log(8.0 * math.pi)
        + log10_k * math.log(10.0)
        + 2.0 * jnp.log(m + 3.0)
        - jnp.log(m + 1.0)
        - jnp.log(m + 2.0)
    )


def gk_alpha(log10_k: jax.Array, m: jax.Array) -> jax.Array:
    """alpha = 8 pi k (m+3)^2 / ((m+1)(m+2)) (1/m^3); overflows float32 above log10 k ~ 36."""
    return jnp.exp(gk_log_alpha(log10_k, m))


def crack_speed(params: Params) -> jax.Array:
    """Crack growth speed c_g = 0.4 c_l (m/s), c_l = sqrt((K + 4G/3) / rho)."""
    return 0.4 * params.p_wave_speed_m_s


@jax.named_call
def damage_cbrt_rate(
    eps_local: jax.Array, params: Params, sharpness: float | None = None
) -> jax.Array:
    """d D^(1/3) / dt (1/s), eq. 24, for a local tensile strain eps_local (...,).

    Computed as exp(ln(c_g / 3) + ln(alpha) / 3 + (m / 3) ln(eps_+)): zero (with zero gradient)
    where eps_+ <= 1e-30, so eps = 0 and compression are safe.
    """
    eps_plus = EPS_SCALE * smooth.relu(eps_local / EPS_SCALE, sharpness)
    ok = eps_plus > _TINY_EPS
    log_eps = jnp.log(jnp.where(ok, eps_plus, 1.0))
    m = params.weibull_m
    log_rate = (
        jnp.log(crack_speed(params) / 3.0)
        + gk_log_alpha(params.weibull_log10_k, m) / 3.0
        + (m / 3.0) * log_eps
    )
    return jnp.where(ok, jnp.exp(jnp.where(ok, log_rate, 0.0)), 0.0)


def local_tensile_strain(sigma_matrix: jax.Array, params: Params) -> jax.Array:
    """Local tensile strain max(sigma_1, 0) / E (dimensionless), (...,).

    sigma_matrix (..., 4) Pa is the undamaged (matrix) stress, sigma_1 its largest principal
    stress (zz included). The paper's sigma_1 / ((1 - D) E) on the damaged stress is the same
    number: the damaged tensile principal stress is (1 - D) times the matrix one.
    """
    return jnp.maximum(max_principal(sigma_matrix), 0.0) / params.youngs_modulus_pa


def failure_time(eps_rate: jax.Array, params: Params) -> jax.Array:
    """Time (s) to D = 1 from D = 0 at a constant local strain rate eps_rate > 0 (1/s).

    With eps = eps_rate t, eq. 24 integrates to
    D^(1/3)(t) = c_g alpha^(1/3) eps_rate^(m/3) t^((m+3)/3) / (m + 3); D = 1 gives
    t_f = ((m+3)^3 / (c_g^3 alpha eps_rate^m))^(1/(m+3)), evaluated in log space. inf where
    eps_rate <= 0.
    """
    m = params.weibull_m
    ok = eps_rate > 0
    log_rate = jnp.log(jnp.where(ok, eps_rate, 1.0))
    log_t = (
        3.0 * jnp.log(m + 3.0)
        - 3.0 * jnp.log(crack_speed(params))
        - gk_log_alpha(params.weibull_log10_k, m)
        - m * log_rate
    ) / (m + 3.0)
    return jnp.where(ok, jnp.exp(log_t), jnp.inf)
