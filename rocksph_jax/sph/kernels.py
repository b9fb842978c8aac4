"""Cubic spline kernel in 2D (Monaghan), the only place W and grad W are defined.

Form of the paper (eq. 2): W = a (2/3 - q^2 + q^3/2) for q < 1, a (2 - q)^3 / 6 for 1 <= q < 2,
with the 2D factor a = 15 / (7 pi h^2). Support radius 2h. All lengths in metres.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

__all__ = ["w", "dw_dr", "norm_2d"]


def norm_2d(h: float) -> float:
    """2D normalisation factor 15 / (7 pi h^2) (1/m^2)."""
    return 15.0 / (7.0 * math.pi * h * h)


@jax.named_call
def w(r: jax.Array, h: float) -> jax.Array:
    """Kernel value W(r, h) (1/m^2); r >= 0 of any shape."""
    q = r / h
    inner = 2.0 / 3.0 - q**2 + 0.5 * q**3
    outer = (jnp.maximum(2.0 - q, 0.0) ** 3) / 6.0
    return norm_2d(h) * jnp.where(q < 1.0, inner, outer)


@jax.named_call
def dw_dr(r: jax.Array, h: float) -> jax.Array:
    """Radial derivative dW/dr (1/m^3); zero at r = 0 and for r >= 2h."""
    q = r / h
    inner = -2.0 * q + 1.5 * q**2
    outer = -0.5 * jnp.maximum(2.0 - q, 0.0) ** 2
    return norm_2d(h) / h * jnp.where(q < 1.0, inner, outer)

