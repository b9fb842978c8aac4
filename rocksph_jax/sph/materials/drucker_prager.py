"""Drucker-Prager shear plasticity with cohesion softening and a non-associated flow rule.

Yield function (eq. 18) F = sqrt(J2) + alpha_phi I1 - k_c with the plane-strain matching of
eq. 19, alpha = tan(phi) / sqrt(9 + 12 tan^2 phi), k_c = 3c / sqrt(9 + 12 tan^2 phi). The plastic
potential has the same form with the dilatancy angle psi (alpha_psi); psi = 0 keeps I1.
Stress (..., 4) = (xx, yy, xy, zz) in Pa, tension positive; angles in rad.

Return (explicit cohesion from the current eps_p): where the yield indicator is on,
d_lambda = F / (G + 9 K alpha_phi alpha_psi), s <- s (1 - G d_lambda / sqrt(J2)),
I1 <- I1 - 9 K alpha_psi d_lambda, eps_p <- eps_p + xi d_lambda (eq. 21, xi of eq. 22).
Tension modes: 'paper' corrects only F > 0 and I1 < 0 (a tensile mean is Grady-Kipp's);
'cap' corrects everywhere after Bui's tension cap I1 <= k_c / alpha_phi.

Smooth twins (sharpness s not None) use `rocksph_jax.sph.smooth` with the natural stress scale
k_c0 = k_c(c0): F_+ = k_c0 relu(F / k_c0), gate step(-I1 / (3 k_c0)), cap excess
k_c0 relu((alpha I1 - k_c) / k_c0). The hard model is the limit s -> infinity.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from rocksph_jax.sph import smooth
from rocksph_jax.sph.materials.elastic import compose, deviator, invariants, safe_sqrt
from rocksph_jax.sph.state import Params

__all__ = [
    "dp_constants",
    "xi",
    "softened_cohesion",
    "yield_function",
    "switch_scale_pa",
    "tension_cap",
    "return_factors",
    "return_map",
    "plane_strain_ucs",
]


def dp_constants(
    friction_angle_rad: jax.Array, cohesion_pa: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Plane-strain DP constants (eq. 19): alpha_phi (dimensionless) and k_c (Pa)."""
    t = jnp.tan(friction_angle_rad)
    root = jnp.sqrt(9.0 + 12.0 * t * t)
    return t / root, 3.0 * cohesion_pa / root


def xi(friction_angle_rad: jax.Array) -> jax.Array:
    """Plastic strain factor of eq. 22: 6 cos(phi) / (sqrt(3) (3 - sin(phi)))."""
    phi = friction_angle_rad
    return 6.0 * jnp.cos(phi) / (math.sqrt(3.0) * (3.0 - jnp.sin(phi)))


def softened_cohesion(
    eps_p: jax.Array, params: Params, sharpness: float | None = None
) -> jax.Array:
    """Cohesion c(eps_p) (Pa), eq. 20: c0 -> c_R linearly over [0, eps_t], c_R after."""
    x = smooth.clip01(eps_p / params.softening_threshold, sharpness)
    return params.cohesion_pa + (params.residual_cohesion_pa - params.cohesion_pa) * x


def yield_function(sigma: jax.Array, alpha_phi: jax.Array, k_c: jax.Array) -> jax.Array:
    """F = sqrt(J2) + alpha_phi I1 - k_c (Pa), (...,)."""
    i1, j2 = invariants(sigma)
    return safe_sqrt(j2) + alpha_phi * i1 - k_c


def switch_scale_pa(params: Params) -> jax.Array:
    """Natural stress scale of the smooth switches: k_c at the intact cohesion c0 (Pa)."""
    return dp_constants(params.friction_angle_rad, params.cohesion_pa)[1]


def tension_cap(
    i1: jax.Array,
    alpha_phi: jax.Array,
    k_c: jax.Array,
    scale_pa: jax.Array,
    sharpness: float | None = None,
) -> jax.Array:
    """Bui's tension cap: I1 <- min(I1, k_c / alpha_phi) (Pa); no cap where alpha_phi = 0."""
    excess = scale_pa * smooth.relu((alpha_phi * i1 - k_c) / scale_pa, sharpness)
    ok = alpha_phi > 0
    return jnp.where(ok, i1 - excess / jnp.where(ok, alpha_phi, 1.0), i1)


@jax.named_call
def return_factors(
    i1: jax.Array,
    sqrt_j2: jax.Array,
    eps_p: jax.Array,
    params: Params,
    *,
    tension: str = "paper",
    sharpness: float | None = None,
    dev_weight: jax.Array | float = 1.0,
    mean_weight: jax.Array | float = 1.0,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The DP return as factors on a (matrix) stress: (I1_new, deviator scale r, d_lambda).

    i1 (...,) Pa and sqrt_j2 (...,) Pa of the stress that is stored. The yield function is
    evaluated on the weakened stress (mean_weight * I1, dev_weight * sqrt(J2)), with the weakened
    moduli (dev_weight G, mean_weight K) in the plastic multiplier, so that applying s <- r s and
    I1 <- I1_new to the stored stress puts the weakened stress on the yield surface (weights 1:
    the plain return). In 'cap' mode the stored I1 is capped first. r lies in [0, 1]: d_lambda is
    bounded by sqrt(J2) / G, a guard that is inactive in the hard model and keeps smooth tails
    from inverting the deviator.
    """
    K, G = params.bulk_modulus_pa, params.shear_modulus_pa
    c = softened_cohesion(eps_p, params, sharpness)
    alpha, k_c = dp_constants(params.friction_angle_rad, c)
    alpha_psi, _ = dp_constants(params.dilatancy_angle_rad, c)
    scale = switch_scale_pa(params)
    if tension == "cap":
        i1 = tension_cap(i1, alpha, k_c, scale, sharpness)
    elif tension != "paper":
        raise ValueError(f"tension = {tension!r}: allowed 'paper' or 'cap'")
    i1_w = mean_weight * i1
    f = dev_weight * sqrt_j2 + alpha * i1_w - k_c
    f_plus = scale * smooth.relu(f / scale, sharpness)
    if tension == "paper":
        f_plus = f_plus * smooth.step(-i1_w / (3.0 * scale), sharpness)
    denom = dev_weight * G + 9.0 * mean_weight * K * alpha * alpha_psi
    ok = denom > 1e-6 * G
    d_lambda = jnp.where(ok, f_plus / jnp.where(ok, denom, 1.0), 0.0)
    d_lambda = jnp.minimum(d_lambda, sqrt_j2 / G)
    has_dev = smooth.divisible(sqrt_j2)
    r = jnp.where(has_dev, 1.0 - G * d_lambda / jnp.where(has_dev, sqrt_j2, 1.0), 1.0)
    return i1 - 9.0 * K * alpha_psi * d_lambda, r, d_lambda


@jax.named_call
def return_map(
    sigma_trial: jax.Array,
    eps_p: jax.Array,
    params: Params,
    *,
    tension: str = "paper",
    sharpness: float | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """DP return of a trial stress (..., 4) Pa: (sigma_new (..., 4), eps_p_new, d_lambda (...,)).

    F(sigma_new) = 0 wherever the return acts (see the module docstring for the modes).
    """
    mean, s = deviator(sigma_trial)
    _, j2 = invariants(sigma_trial)
    i1_new, r, d_lambda = return_factors(
        3.0 * mean, safe_sqrt(j2), eps_p, params, tension=tension, sharpness=sharpness
    )
    sigma_new = compose(i1_new / 3.0, r[..., None] * s)
    return sigma_new, eps_p + xi(params.friction_angle_rad) * d_lambda, d_lambda


def plane_strain_ucs(params: Params, cohesion_pa: jax.Array | None = None) -> jax.Array:
    """Homogeneous plane-strain uniaxial limit stress S (Pa, compression positive).

    Perfectly plastic DP with this flow rule at cohesion `cohesion_pa` (default c0). At the limit
    the stress is stationary, so the strain rate is plastic; eps_zz = 0 then needs
    s_zz / (2 sqrt(J2)) = -alpha_psi; with sigma_xx = 0 and F = 0 (docs/materials.md):

        S = 2 k_c sqrt(1 - 3 a_psi^2) / (1 - 3 a_phi sqrt(1 - 3 a_psi^2) - 3 a_phi a_psi)

    psi = 0: S = 2 k_c / (1 - 3 alpha_phi) (56.9 MPa for c = 15 MPa, phi = 45 deg); psi = phi:
    the Mohr-Coulomb value 2 c cos(phi) / (1 - sin(phi)).
    """
    c = params.cohesion_pa if cohesion_pa is None else cohesion_pa
    alpha, k_c = dp_constants(params.friction_angle_rad, c)
    alpha_psi, _ = dp_constants(params.dilatancy_angle_rad, c)
    root = jnp.sqrt(1.0 - 3.0 * alpha_psi**2)
    return 2.0 * k_c * root / (1.0 - 3.0 * alpha * root - 3.0 * alpha * alpha_psi)
