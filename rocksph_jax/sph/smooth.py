"""Hard switches and their smooth twins, controlled by one `sharpness` (Model.sharpness).

Every switch takes its argument already divided by a natural scale (so it is dimensionless) and
`sharpness=None` for the hard switch. With a float s > 0 the twin has width ~1/s in that scale:

    relu(x)   = max(x, 0)      ->  softplus(s x) / s
    step(x)   = [x > 0]        ->  sigmoid(s x)
    clip01(x) = clip(x, 0, 1)  ->  relu(x) - relu(x - 1)
    minimum_nonneg(a, b)       ->  p-norm soft minimum (exactly 0 when a or b is 0)

`divisible(x)` is the guard of every division by a quantity that can be anywhere in [0, inf):
the smooth twins have exponential tails (softplus(-600) = 1e-261 in float64), and the
derivative of a / x holds 1 / x^2, which underflows to 0 below sqrt(tiny) and turns the
tangent into inf or NaN while the value is still finite.

As s grows each twin converges to its hard switch; in the SPH specimen the smooth curve
approaches the hard one (tests/test_smooth_switches.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["relu", "step", "clip01", "minimum_nonneg", "divisible"]


def divisible(x: jax.Array) -> jax.Array:
    """x > sqrt(tiny) of x's dtype (1.5e-154 in float64, 1.1e-19 in float32): dividing by x is
    safe in value and in derivative (1 / x^2 stays finite and non-zero)."""
    return x > jnp.sqrt(jnp.finfo(jnp.result_type(x)).tiny)


def relu(x: jax.Array, sharpness: float | None) -> jax.Array:
    if sharpness is None:
        return jnp.maximum(x, 0.0)
    return jax.nn.softplus(sharpness * x) / sharpness


def step(x: jax.Array, sharpness: float | None) -> jax.Array:
    if sharpness is None:
        return (x > 0).astype(x.dtype)
    return jax.nn.sigmoid(sharpness * x)


def clip01(x: jax.Array, sharpness: float | None) -> jax.Array:
    """clip(x, 0, 1)."""
    return relu(x, sharpness) - relu(x - 1.0, sharpness)


def minimum_nonneg(a: jax.Array, b: jax.Array, sharpness: float | None) -> jax.Array:
    """min(a, b) for a, b >= 0 whose smooth twin is exactly 0 when either is 0.

    Smooth: lo * (1 + (lo / hi)^s)^(-1/s), the p-norm soft minimum, symmetric in (a, b);
    scale free, so no natural scale is needed.
    """
    if sharpness is None:
        return jnp.minimum(a, b)
    lo, hi = jnp.minimum(a, b), jnp.maximum(a, b)
    ok = divisible(hi)  # below: lo <= hi is ~0 anyway, and lo / hi's derivative would be NaN
    ratio = jnp.where(ok, lo / jnp.where(ok, hi, 1.0), 0.0)
    return lo * (1.0 + ratio**sharpness) ** (-1.0 / sharpness)
