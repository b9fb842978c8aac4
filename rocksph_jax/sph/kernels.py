"""Cubic spline kernel in 2D (Monaghan), the only place W and grad W are defined.

Form of the paper (eq. 2): W = a (2/3 - q^2 + q^3/2) for q < 1, a (2 - q)^3 / 6 for 1 <= q < 2,
with the 2D factor a = 15 / (7 pi h^2). Support radius 2h. All lengths in metres.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

__all__ = ["w", "dw_dr", "norm_2d", "pair_terms"]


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


# where a slot is out (padded, coincident, gated off) its distance is set to this many h: past
# the support 2h, so W and dW/dr are exactly 0 there without a further mask
OUT_OF_SUPPORT_H = 3.0


def pair_terms(r2: jax.Array, ok: jax.Array, h: float, rx: jax.Array, ry: jax.Array
               ) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """(r, W(r), grad_i W = (dW/dr) (x_i - x_j) / r, x and y) of the slots (any shape): r2 the
    squared pair distances (m^2), ok where a slot is a pair (bool), rx, ry = x_i - x_j (m).

    r = sqrt(r2) where ok, else OUT_OF_SUPPORT_H * h: the select comes before the sqrt and the
    division, so a padded slot (r2 = 0) meets neither and its tangents and cotangents stay 0
    (no 0 * inf), and as r is then outside the support, W and dW/dr vanish there exactly with no
    second select. One select on r2, not three on the results, and the division by r once in
    each gradient component: XLA:CPU writes out as an (N, K) plane what has several readers and
    contains a select or a division, so r^2, the pair mask and dW/dr / r are fused into r, gx
    and gy instead (docs/performance.md, Speed XIII). Units: r m, W 1/m^2, grad W 1/m^3."""
    r = jnp.sqrt(jnp.where(ok, r2, (OUT_OF_SUPPORT_H * h) ** 2))
    d = dw_dr(r, h)
    return r, w(r, h), d * rx / r, d * ry / r
