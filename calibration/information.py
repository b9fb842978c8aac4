"""What the measured curve can determine at a point: the Cramer-Rao bound with the crack
sequence's realization spread (`rocksph calibrate --noise-mpa S --information K`).

The report's Laplace intervals come from the exact (forward-mode) Jacobian. Past a curve's main
drop that is the slope of the nearest crack event, 10^2-10^3 x the trend on the ~800-particle
twin (docs/calibration.md), and one run is one realization of the crack sequence: the
intervals then describe neither the data nor the model's trend. This module asks the question
that does not depend on the optimiser: how well could any unbiased estimate from this curve
determine the parameters, near z?

    cov(z_hat) >= (J^T C^-1 J)^-1                                   (Cramer-Rao)

* J (S, P), MPa per latent unit: the trend, central differences of the mean station curve over
  K realizations (seeded latent offsets of norm `realization.RADIUS`, ~0.1 % of each
  parameter) at z +- `step` in each latent coordinate (2 P K runs);
* C (S, S), MPa^2: the stated noise^2 I plus the realization covariance R of 2 K runs around z,
  shrunk half-way to its diagonal (R from 2 K samples is rank-deficient): a measured curve is
  another realization of the crack sequence, so R belongs to the noise of one curve.

The bound is taken for the whole curve and for the stations up to each measured peak (where R
is ~0), converted to the parameters' units with the latent transform's slope (linearised, as
the Laplace intervals), with the largest correlation. It is a bound at the point, not an
interval around a fit: a fit in another minimum gets the bound of that minimum. Differences of
a mean over K runs carry noise that adds spurious information, so the bound is, if anything, too
small; `benchmarks/twin_points.py --information` measures it on the calibration twins.
"""

from __future__ import annotations

from math import erf, sqrt
from typing import Any

import numpy as np

from calibration import realization, search, transforms

__all__ = ["DEFAULT_STEP", "SHRINK", "realization_covariance", "bound", "within_probability",
           "pre_peak", "sample", "summarise", "measure", "from_args",
           "format_lines"]

DEFAULT_STEP = 0.05  # latent: ~5 % of a log-scaled parameter, above the crack events' scale
SHRINK = 0.5  # weight of the diagonal in the realization covariance


def realization_covariance(runs_mpa: np.ndarray, noise_mpa: float,
                           shrink: float = SHRINK) -> np.ndarray:
    """(S, S) station covariance, MPa^2: noise^2 I + (1 - shrink) R + shrink diag(R), R the
    sample covariance (ddof 1) of `runs_mpa` (K, S), the station stress of K realizations."""
    if not 0.0 <= shrink <= 1.0:
        raise ValueError(f"shrink = {shrink} is out of range: allowed [0, 1]")
    r = np.atleast_2d(np.cov(np.asarray(runs_mpa, np.float64), rowvar=False, ddof=1))
    r = (1.0 - shrink) * r + shrink * np.diag(np.diag(r))
    return r + noise_mpa**2 * np.eye(r.shape[0])


def bound(J: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cramer-Rao bound of an unbiased estimate of P parameters from stations of covariance
    `cov` (S, S) and sensitivity `J` (S, P): std (P,) and correlation (P, P) of
    (J^T cov^-1 J)^-1 in the units of J's columns; inf (and NaN correlations) where J does
    not determine them (singular values below 1e-12 of the largest)."""
    J = np.asarray(J, np.float64)
    W = np.linalg.solve(np.linalg.cholesky(np.asarray(cov, np.float64)), J)  # fisher = W^T W
    _, s, vt = np.linalg.svd(W, full_matrices=False)
    if s.size < J.shape[1] or s[-1] <= s[0] * 1e-12:
        return np.full(J.shape[1], np.inf), np.full((J.shape[1],) * 2, np.nan)
    inv = (vt.T / s**2) @ vt
    sd = np.sqrt(np.diag(inv))
    return sd, inv / np.outer(sd, sd)


def within_probability(std: np.ndarray, tol: float) -> np.ndarray:
    """P(|e| < tol) for normal errors e of zero mean and `std` (same units as tol)."""
    return np.array([(1.0 if sd == 0 else erf(tol / (sd * sqrt(2.0)))) if np.isfinite(sd)
                     else 0.0 for sd in np.atleast_1d(np.asarray(std, np.float64))])


def pre_peak(problem) -> np.ndarray:
    """(S_total,) True at the stations up to each curve's measured peak."""
    return np.concatenate([np.arange(p.stations.n) <= int(np.argmax(np.asarray(p.target.stress)))
                           for p in problem.problems])


def sample(problem, z, samples: int, step: float = DEFAULT_STEP, seed: int = 0,
           workers: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """The runs of the bound at latent z: (2 `samples` realizations' station stress (2K, S)
    MPa around z, the trend J (S, P) MPa per latent unit); 2 (P + 1) `samples` forward runs."""
    if samples < 2:
        raise ValueError(f"--information = {samples} is out of range: allowed 0 (off) or >= 2")
    z = np.asarray(z, np.float64)
    P = z.size
    near = realization.offsets(P, 2 * samples, realization.RADIUS, seed)
    pts = [z + d for d in near]
    for k in range(P):
        for sign in (1.0, -1.0):
            pts += [z + sign * step * np.eye(P)[k] + d for d in near[:samples]]
    ys = np.array(search.run_all(lambda zk: realization.stresses(problem, zk), pts, workers)) / 1e6
    means = ys[2 * samples:].reshape(P, 2, samples, -1).mean(axis=2)
    return ys[: 2 * samples], ((means[:, 0] - means[:, 1]) / (2.0 * step)).T


def summarise(problem, z, centre_mpa: np.ndarray, J: np.ndarray, noise_mpa: float,
              shrink: float | None = SHRINK) -> list[dict[str, Any]]:
    """Per window (whole curve; up to the peaks) the bound of `sample`'s runs: std, 3-sigma
    half-width and relative std of each parameter (user units), the correlation and its
    largest entry. shrink None: the noise alone (a curve the model reproduces exactly)."""
    if not noise_mpa > 0:
        raise ValueError(f"--noise-mpa = {noise_mpa} is out of range: allowed > 0 (MPa)")
    z = np.asarray(z, np.float64)
    P = z.size
    cov = (noise_mpa**2 * np.eye(J.shape[0]) if shrink is None
           else realization_covariance(centre_mpa, noise_mpa, shrink))
    x = np.asarray(problem.values(z), np.float64)
    slope = np.asarray(transforms.latent_slope(problem.specs, z), np.float64)
    pre = pre_peak(problem)
    windows = []
    for name, mask in (("whole curve", np.ones_like(pre)), ("up to the peak", pre)):
        sd_z, corr = bound(J[mask], cov[np.ix_(mask, mask)])
        sd = slope * sd_z
        corr = np.nan_to_num(corr, nan=1.0)
        windows.append({"window": name, "stations": int(mask.sum()),
                        "std": [_finite(v) for v in sd],
                        "half_width_3sigma": [_finite(3 * v) for v in sd],
                        "rel_std": [_finite(v / abs(xi)) if xi else None
                                    for v, xi in zip(sd, x, strict=True)],
                        "correlation": corr.tolist(),
                        "max_abs_correlation": float(np.abs(corr - np.eye(P)).max())})
    return windows


def measure(problem, z, samples: int, noise_mpa: float, step: float = DEFAULT_STEP,
            seed: int = 0, workers: int = 1) -> dict[str, Any]:
    """The bound at latent z of `problem` (a fit problem or a joint one): `sample`, then
    `summarise` with the realization covariance shrunk by SHRINK."""
    centre, J = sample(problem, z, samples, step, seed, workers)
    post = ~pre_peak(problem)
    return {"samples": int(samples), "step_latent": float(step), "noise_MPa": float(noise_mpa),
            "runs": 2 * (J.shape[1] + 1) * samples,
            "at": dict(zip(problem.names, np.asarray(problem.values(z)).tolist(), strict=True)),
            "realization_std_post_peak_MPa": float(np.sqrt(np.mean(np.var(
                centre[:, post], axis=0, ddof=1)))) if post.any() else 0.0,
            "windows": summarise(problem, z, centre, J, noise_mpa)}


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def from_args(args, problem, z, workers: int) -> dict[str, Any] | None:
    """`rocksph calibrate --information K` (with --noise-mpa): `measure` at the fit; None
    when off."""
    if not args.information:
        return None
    print(f"information bound: {2 * (len(problem.names) + 1) * args.information} forward runs")
    return measure(problem, z, args.information, args.noise_mpa, seed=args.seed,
                   workers=workers)


def format_lines(rec: dict[str, Any], specs) -> list[str]:
    """The report's lines of a `measure` record (specs: the fitted ParamSpecs)."""
    lines = [f"information bound (Cramer-Rao; the curve's trend from the mean of "
             f"{rec['samples']} realizations at +-{rec['step_latent']:g} latent, noise "
             f"{rec['noise_MPa']:g} MPa plus the realization spread, "
             f"{rec['realization_std_post_peak_MPa']:.3g} MPa RMS past the peak; "
             f"{rec['runs']} runs): the least uncertainty any unbiased estimate from this curve "
             "can have near the fit"]
    for w in rec["windows"]:
        cells = []
        for s, hw, rel in zip(specs, w["half_width_3sigma"], w["rel_std"], strict=True):
            if hw is None:
                cells.append(f"{s.name} undetermined")
            else:
                pct = "" if rel is None else f" ({100 * rel:.3g} % std)"
                unit = f" {s.unit}" if s.unit not in ("", "1") else ""
                cells.append(f"{s.name} +-{hw:.4g}{unit}{pct}")
        lines.append(f"  {w['window']} ({w['stations']} stations, 3 sigma): " + "; ".join(cells)
                     + f"; largest correlation {w['max_abs_correlation']:.3f}")
    return lines
