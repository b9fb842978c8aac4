"""Platen kinematics: the top platen moves down at `speed` after a smoothstep velocity ramp.

v(t) = speed * s(t / T) with s(x) = 3x^2 - 2x^3 on [0, 1] and 1 after, T the ramp time (s).
Displacement (downward positive, m): speed * T * (x^3 - x^4 / 2) during the ramp, which is
speed * T / 2 at its end, and speed * (t - T / 2) after.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

__all__ = ["platen_velocity", "platen_displacement", "time_to_displacement"]


def platen_velocity(t, speed, ramp_time):
    """Downward speed of the top platen at time t (m/s); jnp, traceable."""
    x = jnp.clip(t / jnp.maximum(ramp_time, 1e-30), 0.0, 1.0)
    return speed * x * x * (3.0 - 2.0 * x)


def platen_displacement(t, speed, ramp_time):
    """Downward displacement of the top platen at time t (m); exact integral of the velocity."""
    T = jnp.maximum(ramp_time, 1e-30)
    x = jnp.clip(t / T, 0.0, 1.0)
    during = speed * T * (x**3 - 0.5 * x**4)
    after = speed * (t - 0.5 * T)
    return jnp.where(t < T, during, after)


def time_to_displacement(disp_m: float, speed: float, ramp_time: float) -> float:
    """Host-side inverse: the time at which the platen has moved `disp_m` (s)."""
    if speed <= 0:
        raise ValueError(f"loading.platen_speed_m_s = {speed!r} must be > 0 to reach a strain")
    if disp_m >= 0.5 * speed * ramp_time:
        return disp_m / speed + 0.5 * ramp_time
    lo, hi = 0.0, ramp_time  # bisection on the monotone ramp part
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        x = mid / ramp_time
        if speed * ramp_time * (x**3 - 0.5 * x**4) < disp_m:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi) if math.isfinite(lo) else hi
