"""Shared set-up of the material tests: the Table 1 rock as Params, a Model, stress builders and
independent numpy references for the checks (fast: no per-shape compiles)."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from rocksph_jax.sph.state import Model, Params

ROCK = dict(
    density_kg_m3=2410.0,
    bulk_modulus_pa=3.31e9,
    shear_modulus_pa=2.5e9,
    cohesion_pa=15e6,
    residual_cohesion_pa=1.5e6,
    friction_angle_rad=math.radians(45.0),
    dilatancy_angle_rad=0.0,
    softening_threshold=3e-3,
    weibull_log10_k=32.0,
    weibull_m=9.0,
    platen_speed_m_s=0.2,
    platen_friction=0.3,
    ramp_time_s=2.4e-4,
    dt_s=1e-7,
    av_alpha=1.0,
    av_beta=1.0,
    artificial_stress_eps=0.3,
    xsph_eps=0.5,
    contact_chi=0.5,
)
N = 64  # batch size of most checks: one compile per function, Model and dtype


def rock(dtype=jnp.float64, **changes: float) -> Params:
    """Table 1 sandstone (c0 = 15 MPa, c_R = 1.5 MPa, phi = 45 deg, psi = 0) with `changes`."""
    return Params.create(dtype=dtype, **{**ROCK, **changes})


def perfectly_plastic(dtype=jnp.float64, **changes: float) -> Params:
    """The rock without softening (c_R = c0)."""
    return rock(dtype, residual_cohesion_pa=ROCK["cohesion_pa"], **changes)


def model(**changes) -> Model:
    """A small specimen Model (geometry unused by the material point); hard switches."""
    return Model(**{**dict(width_m=0.05, height_m=0.1, dx_m=0.001, dtype="float64"), **changes})


def stress(xx=0.0, yy=0.0, xy=0.0, zz=0.0, dtype=jnp.float64):
    """One stress (4,) in Pa, tension positive."""
    return jnp.asarray([xx, yy, xy, zz], dtype)


def random_stresses(n: int = N, scale: float = 40e6, seed: int = 0, dtype=jnp.float64):
    """Deterministic (n, 4) stresses, entries uniform in [-scale, scale] Pa."""
    rng = np.random.default_rng(seed)
    return jnp.asarray(rng.uniform(-scale, scale, size=(n, 4)), dtype)


def tile_rows(x, n: int = N):
    """Repeat the rows of x (k, ...) cyclically to n rows (reuses the compiled batch shape)."""
    x = np.asarray(x)
    return jnp.asarray(x[np.arange(n) % x.shape[0]])


def np_invariants(sig):
    """I1 (Pa) and J2 (Pa^2) of (..., 4) stresses, numpy."""
    sig = np.asarray(sig, np.float64)
    i1 = sig[..., 0] + sig[..., 1] + sig[..., 3]
    m = i1 / 3
    j2 = 0.5 * ((sig[..., 0] - m) ** 2 + (sig[..., 1] - m) ** 2 + (sig[..., 3] - m) ** 2)
    return i1, j2 + sig[..., 2] ** 2


def np_deviator(sig):
    """Mean stress (...,) and deviator (..., 4), numpy."""
    sig = np.asarray(sig, np.float64)
    mean = np_invariants(sig)[0] / 3
    return mean, sig - mean[..., None] * np.array([1.0, 1.0, 0.0, 1.0])


def np_dp(phi_rad, cohesion_pa):
    """Plane-strain DP constants (alpha, k_c) of eq. 19, numpy."""
    t = np.tan(phi_rad)
    root = np.sqrt(9 + 12 * t * t)
    return t / root, 3 * np.asarray(cohesion_pa) / root


def np_yield(sig, alpha, k_c):
    """F = sqrt(J2) + alpha I1 - k_c (Pa), numpy."""
    i1, j2 = np_invariants(sig)
    return np.sqrt(j2) + alpha * i1 - k_c


def yielding_compressive(n: int = N, seed: int = 0, scale: float = 80e6):
    """(n, 4) trial stresses with I1 < 0 and F > 0 for the rock at eps_p = 0 (c0 = 15 MPa)."""
    sig = np.asarray(random_stresses(8 * n, scale=scale, seed=seed))
    alpha, k_c = np_dp(math.radians(45.0), 15e6)
    keep = (np_invariants(sig)[0] < 0) & (np_yield(sig, alpha, k_c) > 0)
    assert keep.sum() >= n
    return jnp.asarray(sig[np.flatnonzero(keep)[:n]])
