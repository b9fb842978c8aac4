"""Calibration losses on the station grid: pure jnp functions of the sampled stresses.

All quantities are evaluated by the *same* estimator on the simulated and on the measured curve
(both sampled at the stations), so a curve fitted to itself has zero loss exactly:

* curve term:  NRMSE = sqrt(mean_i (s_i - m_i)^2) / peak(m)          (normalised by peak stress)
* peak stress: (max_i s_i - max_i m_i) / max_i m_i
* peak strain: (soft-argmax strain of s - that of m) / that of m; soft-argmax weights
  softmax((s_i - max s) / (tau max m)), tau ~ 0.02: stations within a few % of the peak share it
* pre-peak modulus: (E(s) - E(m)) / E(m), E the least-squares slope over a fixed station mask
  (measured stress in [lo, hi] x peak before the measured peak)

Post-peak features (robust descriptions of the part of the curve that is a sequence of crack
events, where station-by-station differences are ill-posed); P is the measured peak, e_p the
measured peak strain, and the post-peak stations are those after the measured peak (a fixed
mask of the target):

* drop strain: e_d(s) = sum over post-peak stations of de_i sigmoid((s_i - P/2) / (tau P)),
  the strain over which the stress stays above half the peak after it; (e_d(s) - e_d(m)) / e_p
* residual level: mean stress over the last quarter of the post-peak strain range; difference
  / P
* post-peak energy: trapezoid integral of the stress over the post-peak stations (J/m^3 when
  the stress is in Pa); difference / (P e_p)

`residuals` stacks them, each times sqrt(its weight), so loss = sum(residuals^2)
= w_c NRMSE^2 + w_p dpeak^2 + w_e dstrain^2 + w_E dmodulus^2 + w_d ddrop^2 + w_r dres^2
+ w_W denergy^2 (the Gauss-Newton form). The post-peak weights are 0 by default.
Stresses in any one unit (Pa inside); strains as fractions; every term is dimensionless.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["LossWeights", "Target", "make_target", "nrmse", "peak_stress", "peak_strain",
           "modulus", "drop_strain", "residual_level", "post_peak_energy", "residuals", "loss",
           "loss_terms", "N_EXTRA", "POST_PEAK"]

# residuals after the curve block: peak stress, peak strain, modulus, then the post-peak
# features drop strain, residual level, post-peak energy
N_EXTRA = 6
POST_PEAK = ("drop_strain", "residual", "energy")  # their LossWeights fields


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
    drop_strain: jax.Array | float = 0.0
    residual: jax.Array | float = 0.0
    energy: jax.Array | float = 0.0

    def __post_init__(self) -> None:
        for f in ("curve", "peak_stress", "peak_strain", "modulus", *POST_PEAK):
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
    modulus window; post (S,) 0/1 of the stations after the measured peak; tail (S,) 0/1 of
    the last quarter of the post-peak strain range. peak, peak_strain, modulus, drop_strain,
    residual, energy are the measured values of the estimators.
    """

    strain: jax.Array
    stress: jax.Array
    mask: jax.Array
    peak: jax.Array
    peak_strain: jax.Array
    modulus: jax.Array
    post: jax.Array
    tail: jax.Array
    drop_strain: jax.Array
    residual: jax.Array
    energy: jax.Array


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


def _spacing(strain: jax.Array) -> jax.Array:
    """Strain interval each station stands for (S,): half the gaps to its neighbours."""
    gaps = jnp.diff(strain)
    return 0.5 * (jnp.concatenate([gaps[:1], gaps]) + jnp.concatenate([gaps, gaps[-1:]]))


def drop_strain(strain: jax.Array, stress: jax.Array, post: jax.Array,
                peak: jax.Array | float, tau: jax.Array | float = 0.02) -> jax.Array:
    """Strain (fraction) over which the post-peak stations stay above half of `peak`:
    sum_i post_i de_i sigmoid((s_i - peak / 2) / (tau peak))."""
    above = jax.nn.sigmoid((stress - 0.5 * peak) / (tau * peak))
    return jnp.sum(post * _spacing(strain) * above)


def residual_level(stress: jax.Array, tail: jax.Array) -> jax.Array:
    """Mean stress over the `tail` stations (same unit)."""
    return jnp.sum(tail * stress) / jnp.maximum(jnp.sum(tail), 1.0)


def post_peak_energy(strain: jax.Array, stress: jax.Array, post: jax.Array) -> jax.Array:
    """Trapezoid integral of the stress over consecutive post-peak stations (stress x strain;
    J/m^3 for a stress in Pa)."""
    both = post[1:] * post[:-1]
    return jnp.sum(both * 0.5 * (stress[1:] + stress[:-1]) * jnp.diff(strain))


def _post_masks(e: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(post, tail) station masks of a measured curve (float 0/1)."""
    i_pk = int(np.argmax(s))
    post = np.arange(e.size) >= i_pk  # the peak station starts the post-peak integral
    tail = post & (e >= e[i_pk] + 0.75 * (e[-1] - e[i_pk]))
    if not tail.any():
        tail[-1] = True
    return post.astype(np.float64), tail.astype(np.float64)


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
    post, tail = _post_masks(e, s)
    ej, sj, pj = jnp.asarray(e), jnp.asarray(s), jnp.asarray(post)
    return Target(
        strain=ej, stress=sj, mask=jnp.asarray(mask),
        peak=jnp.asarray(peak), peak_strain=peak_strain(ej, sj, peak, tau),
        modulus=modulus(ej, sj, jnp.asarray(mask)), post=pj, tail=jnp.asarray(tail),
        drop_strain=drop_strain(ej, sj, pj, peak, tau),
        residual=residual_level(sj, jnp.asarray(tail)),
        energy=post_peak_energy(ej, sj, pj),
    )


def _post_peak_errors(sim: jax.Array, t: Target, tau) -> tuple[jax.Array, ...]:
    """(drop strain, residual level, energy) relative errors of `sim` against `t`."""
    d_drop = (drop_strain(t.strain, sim, t.post, t.peak, tau) - t.drop_strain) / t.peak_strain
    d_res = (residual_level(sim, t.tail) - t.residual) / t.peak
    d_energy = (post_peak_energy(t.strain, sim, t.post) - t.energy) / (t.peak * t.peak_strain)
    return d_drop, d_res, d_energy


def residuals(sim: jax.Array, target: Target, weights: LossWeights) -> jax.Array:
    """Weighted residual vector (S + N_EXTRA,): curve block, peak stress, peak strain, modulus,
    drop strain, residual level, post-peak energy."""
    dtype = sim.dtype
    t = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), target)
    w = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), weights)
    n = sim.shape[0]
    curve = jnp.sqrt(w.curve / n) * (sim - t.stress) / t.peak
    d_peak = (peak_stress(sim) - t.peak) / t.peak
    d_strain = (peak_strain(t.strain, sim, t.peak, w.tau) - t.peak_strain) / t.peak_strain
    d_mod = (modulus(t.strain, sim, t.mask) - t.modulus) / t.modulus
    d_drop, d_res, d_energy = _post_peak_errors(sim, t, w.tau)
    extra = jnp.stack([jnp.sqrt(w.peak_stress) * d_peak, jnp.sqrt(w.peak_strain) * d_strain,
                       jnp.sqrt(w.modulus) * d_mod, jnp.sqrt(w.drop_strain) * d_drop,
                       jnp.sqrt(w.residual) * d_res, jnp.sqrt(w.energy) * d_energy])
    return jnp.concatenate([curve, extra])


def loss(sim: jax.Array, target: Target, weights: LossWeights) -> jax.Array:
    """sum(residuals^2) (dimensionless)."""
    r = residuals(sim, target, weights)
    return jnp.sum(r * r)


def loss_terms(sim: np.ndarray, target: Target, weights: LossWeights) -> dict[str, float]:
    """Unweighted terms for reports: nrmse, peak/peak-strain/modulus relative errors, and the
    post-peak drop-strain (/ peak strain), residual (/ peak) and energy (/ peak x peak strain)
    errors."""
    sim = jnp.asarray(sim, jnp.asarray(target.stress).dtype)
    t, w = target, weights
    return {
        "nrmse": float(nrmse(sim, t.stress, t.peak)),
        "peak_stress_rel_error": float((peak_stress(sim) - t.peak) / t.peak),
        "peak_strain_rel_error": float((peak_strain(t.strain, sim, t.peak, w.tau)
                                        - t.peak_strain) / t.peak_strain),
        "modulus_rel_error": float((modulus(t.strain, sim, t.mask) - t.modulus) / t.modulus),
        **dict(zip(("drop_strain_error", "residual_error", "energy_error"),
                   (float(v) for v in _post_peak_errors(sim, t, w.tau)), strict=True)),
        "loss": float(loss(sim, t, w)),
    }
