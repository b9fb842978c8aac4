"""Hypoelastic plane-strain elasticity: invariants, principal stresses, Jaumann stress rate.

Stress arrays are (..., 4) with columns (xx, yy, xy, zz) in Pa, tension positive; zz is the
plane-strain out-of-plane stress. Velocity gradients are (..., 2, 2) with
grad_v[..., a, b] = d v_a / d x_b (1/s). Moduli in Pa.

Every square root and division on a traced path is guarded with the double-`where` trick, so
gradients stay finite at zero deviator and at equal principal stresses.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rocksph_jax.sph.state import XX, XY, YY, ZZ

__all__ = [
    "TINY_PA2",
    "safe_sqrt",
    "invariants",
    "deviator",
    "compose",
    "sqrt_j2",
    "principal_in_plane",
    "max_principal",
    "jaumann_rate",
    "youngs_modulus",
    "plane_strain_modulus",
    "poisson_ratio",
]

# Squared-stress threshold (Pa^2) below which a deviator counts as zero: 1e-10 Pa, far below any
# physical stress, and representable in float32.
TINY_PA2 = 1e-20


def safe_sqrt(x: jax.Array) -> jax.Array:
    """sqrt(x) (x in Pa^2) with a zero gradient, not inf, where x <= TINY_PA2."""
    ok = x > TINY_PA2
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, x, 1.0)), 0.0)


def deviator(sigma: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Mean stress p = I1 / 3 (...,) and deviator s (..., 4) = sigma - p (xx, yy, zz only), Pa."""
    mean = (sigma[..., XX] + sigma[..., YY] + sigma[..., ZZ]) / 3.0
    iso = jnp.stack([mean, mean, jnp.zeros_like(mean), mean], axis=-1)
    return mean, sigma - iso


def compose(mean: jax.Array, s: jax.Array) -> jax.Array:
    """Stress (..., 4) Pa from a mean stress (...,) and a deviator (..., 4); inverts deviator."""
    iso = jnp.stack([mean, mean, jnp.zeros_like(mean), mean], axis=-1)
    return s + iso


def invariants(sigma: jax.Array) -> tuple[jax.Array, jax.Array]:
    """I1 = xx + yy + zz (Pa) and J2 = s:s / 2 (Pa^2), xy counted twice; shapes (...,)."""
    mean, s = deviator(sigma)
    j2 = 0.5 * (s[..., XX] ** 2 + s[..., YY] ** 2 + s[..., ZZ] ** 2) + s[..., XY] ** 2
    return 3.0 * mean, j2


def sqrt_j2(sigma: jax.Array) -> jax.Array:
    """sqrt(J2) (Pa), (...,); gradient finite (zero) at a hydrostatic state."""
    return safe_sqrt(invariants(sigma)[1])


@jax.named_call
def principal_in_plane(sigma: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """In-plane principal stresses s1 >= s2 (Pa) and the angle theta (rad) of s1 from x.

    theta = atan2(2 xy, xx - yy) / 2 in (-pi/2, pi/2]; 0 where the in-plane stress is isotropic.
    Gradients are finite for equal principal values (the radius is a guarded sqrt).
    """
    centre = 0.5 * (sigma[..., XX] + sigma[..., YY])
    half_diff = 0.5 * (sigma[..., XX] - sigma[..., YY])
    shear = sigma[..., XY]
    r2 = half_diff**2 + shear**2
    radius = safe_sqrt(r2)
    ok = r2 > TINY_PA2
    y, x = jnp.where(ok, shear, 0.0), jnp.where(ok, half_diff, 1.0)
    theta = jnp.where(ok, 0.5 * jnp.arctan2(y, x), 0.0)
    return centre + radius, centre - radius, theta


def max_principal(sigma: jax.Array) -> jax.Array:
    """Largest principal stress of the 3D plane-strain tensor, max(s1, zz) (Pa), (...,)."""
    s1, _, _ = principal_in_plane(sigma)
    return jnp.maximum(s1, sigma[..., ZZ])


@jax.named_call
def jaumann_rate(
    sigma: jax.Array,
    grad_v: jax.Array,
    bulk_modulus_pa: jax.Array,
    shear_modulus_pa: jax.Array,
) -> jax.Array:
    """Hypoelastic plane-strain Jaumann stress rate d sigma / dt (..., 4), Pa/s.

    sigma (..., 4) Pa; grad_v (..., 2, 2) 1/s. With eps = sym(grad_v) (eps_zz = 0), tr = eps_xx +
    eps_yy and spin w_ab = (dv_a/dx_b - dv_b/dx_a) / 2:

        rate = 2G (eps - tr/3 I) + K tr I + sigma^{ac} w^{bc} + sigma^{cb} w^{ac}

    so d sigma_zz / dt = (K - 2G/3) tr (the out-of-plane stress does not rotate). For a rigid
    rotation v = (-w y, w x) of sigma_xx = s, d sigma_xy / dt = s w.
    """
    K, G = bulk_modulus_pa, shear_modulus_pa
    exx, eyy = grad_v[..., 0, 0], grad_v[..., 1, 1]
    exy = 0.5 * (grad_v[..., 0, 1] + grad_v[..., 1, 0])
    w = 0.5 * (grad_v[..., 0, 1] - grad_v[..., 1, 0])  # w_xy = -w_yx
    tr = exx + eyy
    lam = K - 2.0 * G / 3.0
    sxx, syy, sxy = sigma[..., XX], sigma[..., YY], sigma[..., XY]
    d_xx = 2.0 * G * exx + lam * tr + 2.0 * sxy * w
    d_yy = 2.0 * G * eyy + lam * tr - 2.0 * sxy * w
    d_xy = 2.0 * G * exy + (syy - sxx) * w
    d_zz = lam * tr
    return jnp.stack([d_xx, d_yy, d_xy, d_zz], axis=-1)


def youngs_modulus(bulk_modulus_pa: jax.Array, shear_modulus_pa: jax.Array) -> jax.Array:
    """E = 9KG / (3K + G) (Pa)."""
    K, G = bulk_modulus_pa, shear_modulus_pa
    return 9.0 * K * G / (3.0 * K + G)


def poisson_ratio(bulk_modulus_pa: jax.Array, shear_modulus_pa: jax.Array) -> jax.Array:
    """nu = (3K - 2G) / (2 (3K + G)) (dimensionless)."""
    K, G = bulk_modulus_pa, shear_modulus_pa
    return (3.0 * K - 2.0 * G) / (2.0 * (3.0 * K + G))


def plane_strain_modulus(bulk_modulus_pa: jax.Array, shear_modulus_pa: jax.Array) -> jax.Array:
    """E' = E / (1 - nu^2) = 4G (K + G/3) / (K + 4G/3) (Pa): uniaxial stress, eps_zz = 0."""
    K, G = bulk_modulus_pa, shear_modulus_pa
    return 4.0 * G * (K + G / 3.0) / (K + 4.0 * G / 3.0)
