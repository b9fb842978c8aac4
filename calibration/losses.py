"""Calibration losses on the station grid: pure jnp functions of the sampled stresses.

All quantities are evaluated by the *same* estimator on the simulated and on the measured curve
(both sampled at the stations), so a curve fitted to itself has zero loss exactly:

* curve term:  NRMSE = sqrt(mean_i (s_i - m_i)^2) / peak(m)          (normalised by peak stress)
* peak stress: (max_i s_i - max_i m_i) / max_i m_i
* peak strain: (soft-argmax strain of s - that of m) / that of m; soft-argmax weights
  softmax((s_i - max s) / (tau max m)), tau ~ 0.02: stations within a few % of the peak share it
* pre-peak modulus: (E(s) - E(m)) / E(m), E the least-squares slope over a fixed station mask
  (measured stress in [lo, hi] x peak before the measured peak)

`residuals` stacks them, each times sqrt(its weight), so loss = sum(residuals^2)
= w_c NRMSE^2 + w_p dpeak^2 + w_e dstrain^2 + w_E dmodulus^2 (the Gauss-Newton form).
Stresses in any one unit (Pa inside); strains as fractions; every term is dimensionless.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["LossWeights", "Target", "make_target", "nrmse", "peak_stress", "peak_strain",
           "modulus", "residuals", "loss", "loss_terms", "N_EXTRA"]

N_EXTRA = 3  # residuals after the curve block: peak stress, peak strain, modulus


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class LossWeights:
    """Weights of the four terms (dimensionless, >= 0) and the soft-argmax width `tau`
    (fraction of the measured peak stress). The modulus weight is small by default: the slope of
    a noisy digitised pre-peak segment is uncertain by a few % (0.5 % noise gave 2.8 %), and
    with the elastic constants fixed the term can only pull the strength parameters."""

    curve: jax.Array | float = 1.0
    peak_stress: jax.Array | float = 1.0
    peak_strain: jax.Array | float = 0.5
    modulus: jax.Array | float = 0.1
    tau: jax.Array | float = 0.02

    def __post_init__(self) -> None:
        for f in ("curve", "peak_stress", "peak_strain", "modulus"):
            v = getattr(self, f)
            if isinstance(v, float | int) and not v >= 0:
                raise ValueError(f"loss weight {f} = {v!r} is out of range: allowed >= 0")
        if isinstance(self.tau, float | int) and not self.tau > 0:
            raise ValueError(f"loss tau = {self.tau!r} is out of range: allowed > 0")

    def as_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Target:
    """The measured curve on the stations and its fixed estimator inputs.

    strain (S,) station strains; stress (S,) measured stress there; mask (S,) 0/1 of the
    modulus window. peak, peak_strain, modulus are the measured values of the estimators.
    """

    strain: jax.Array
    stress: jax.Array
    mask: jax.Array
    peak: jax.Array
    peak_strain: jax.Array
    modulus: jax.Array


def nrmse(sim: jax.Array, meas: jax.Array, peak: jax.Array | float) -> jax.Array:
    """sqrt(mean((sim - meas)^2)) / peak (dimensionless)."""
    return jnp.sqrt(jnp.mean((sim - meas) ** 2)) / peak


def peak_stress(stress: jax.Array) -> jax.Array:
    """Largest station stress (same unit)."""
    return jnp.max(stress)


def peak_strain(strain: jax.Array, stress: jax.Array, scale: jax.Array | float,
                tau: jax.Array | float = 0.02) -> jax.Array:
    """Soft-argmax strain: sum_i e_i softmax((s_i - max s) / (tau scale)) (fraction)."""
    w = jax.nn.softmax((stress - jnp.max(stress)) / (tau * scale))
    return jnp.sum(w * strain)


def modulus(strain: jax.Array, stress: jax.Array, mask: jax.Array) -> jax.Array:
    """Least-squares slope d stress / d strain over the masked stations (stress unit)."""
    n = jnp.maximum(jnp.sum(mask), 1.0)
    em = jnp.sum(mask * strain) / n
    sm = jnp.sum(mask * stress) / n
    de = mask * (strain - em)
    return jnp.sum(de * (stress - sm)) / jnp.maximum(jnp.sum(de * de), 1e-300)


def make_target(strain: np.ndarray, stress: np.ndarray, window: tuple[float, float] = (0.1, 0.5),
                tau: float = 0.02) -> Target:
    """Target of a measured curve already resampled on the stations (host numpy in, float64).

    The modulus window keeps stations before the measured peak whose stress lies in
    [window[0], window[1]] x peak (at least two stations: else the first two stations).
    """
    e = np.asarray(strain, np.float64)
    s = np.asarray(stress, np.float64)
    lo, hi = window
    if not 0 <= lo < hi <= 1:
        raise ValueError(f"modulus window {window!r} is out of range: allowed 0 <= lo < hi <= 1")
    peak = float(np.max(s))
    if not peak > 0:
        raise ValueError("target: the measured stress at the stations has no positive peak")
    i_pk = int(np.argmax(s))
    mask = (np.arange(e.size) <= i_pk) & (s >= lo * peak) & (s <= hi * peak)
    if mask.sum() < 2:
        mask = np.zeros(e.size, bool)
        mask[: max(2, min(i_pk + 1, e.size))] = True
    mask = mask.astype(np.float64)
    return Target(
        strain=jnp.asarray(e), stress=jnp.asarray(s), mask=jnp.asarray(mask),
        peak=jnp.asarray(peak), peak_strain=peak_strain(jnp.asarray(e), jnp.asarray(s), peak, tau),
        modulus=modulus(jnp.asarray(e), jnp.asarray(s), jnp.asarray(mask)),
    )


def residuals(sim: jax.Array, target: Target, weights: LossWeights) -> jax.Array:
    """Weighted residual vector (S + 3,): curve block, peak stress, peak strain, modulus."""
    dtype = sim.dtype
    t = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), target)
    w = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), weights)
    n = sim.shape[0]
    curve = jnp.sqrt(w.curve / n) * (sim - t.stress) / t.peak
    d_peak = (peak_stress(sim) - t.peak) / t.peak
    d_strain = (peak_strain(t.strain, sim, t.peak, w.tau) - t.peak_strain) / t.peak_strain
    d_mod = (modulus(t.strain, sim, t.mask) - t.modulus) / t.modulus
    extra = jnp.stack([jnp.sqrt(w.peak_stress) * d_peak, jnp.sqrt(w.peak_strain) * d_strain,
                       jnp.sqrt(w.modulus) * d_mod])
    return jnp.concatenate([curve, extra])


def loss(sim: jax.Array, target: Target, weights: LossWeights) -> jax.Array:
    """sum(residuals^2) (dimensionless)."""
    r = residuals(sim, target, weights)
    return jnp.sum(r * r)


def loss_terms(sim: np.ndarray, target: Target, weights: LossWeights) -> dict[str, float]:
    """Unweighted terms for reports: nrmse, peak/peak-strain/modulus relative errors."""
    sim = jnp.asarray(sim, jnp.asarray(target.stress).dtype)
    t, w = target, weights
    return {
        "nrmse": float(nrmse(sim, t.stress, t.peak)),
        "peak_stress_rel_error": float((peak_stress(sim) - t.peak) / t.peak),
        "peak_strain_rel_error": float((peak_strain(t.strain, sim, t.peak, w.tau)
                                        - t.peak_strain) / t.peak_strain),
        "modulus_rel_error": float((modulus(t.strain, sim, t.mask) - t.modulus) / t.modulus),
        "loss": float(loss(sim, t, w)),
    }
