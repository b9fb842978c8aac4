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
a mean over K runs carry noise (R / (2 K step^2) per column) that would add spurious
information; its expectation is removed from the Fisher matrix, and a combination left with no
positive information is reported undetermined. `benchmarks/twin_points.py --information`
measures the bound on the calibration twins.
"""

from __future__ import annotations

from math import erf, sqrt
from typing import Any

import numpy as np

from calibration import realization, search, transforms

__all__ = ["DEFAULT_STEP", "SHRINK", "UNDETERMINED_SHARE", "realization_covariance", "fisher",
           "bound", "within_probability", "run_count", "sample", "summarise", "measure",
           "from_args", "format_lines"]

DEFAULT_STEP = 0.05  # latent: ~5 % of a log-scaled parameter, above the crack events' scale
SHRINK = 0.5  # weight of the diagonal in the realization covariance
UNDETERMINED_SHARE = 0.01  # of a parameter's unit vector in combinations without information


def realization_covariance(runs_mpa: np.ndarray, noise_mpa: float,
                           shrink: float = SHRINK) -> np.ndarray:
    """(S, S) station covariance, MPa^2: noise^2 I + (1 - shrink) R + shrink diag(R), R the
    sample covariance (ddof 1) of `runs_mpa` (K, S), the station stress of K realizations."""
    if not 0.0 <= shrink <= 1.0:
        raise ValueError(f"shrink = {shrink} is out of range: allowed [0, 1]")
    r = np.atleast_2d(np.cov(np.asarray(runs_mpa, np.float64), rowvar=False, ddof=1))
    r = (1.0 - shrink) * r + shrink * np.diag(np.diag(r))
    return r + noise_mpa**2 * np.eye(r.shape[0])


def fisher(J: np.ndarray, cov: np.ndarray, j_noise_cov: np.ndarray | None = None) -> np.ndarray:
    """J^T cov^-1 J (P, P) for stations of covariance `cov` (S, S) and sensitivity `J` (S, P).
    `j_noise_cov` (S, S): the covariance of the noise of each column of an estimated J
    (independent between columns, as differences of separate runs); its expectation,
    tr(cov^-1 j_noise_cov) on the diagonal, is removed, so that the result is unbiased for the
    J without noise (a noisy J alone adds spurious information)."""
    L = np.linalg.cholesky(np.asarray(cov, np.float64))
    W = np.linalg.solve(L, np.asarray(J, np.float64))
    F = W.T @ W
    if j_noise_cov is not None:
        X = np.linalg.solve(L, np.linalg.solve(L, np.asarray(j_noise_cov, np.float64)).T)
        F = F - np.trace(X) * np.eye(F.shape[0])
    return F


def bound(J: np.ndarray, cov: np.ndarray,
          j_noise_cov: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Cramer-Rao bound of an unbiased estimate of P parameters from stations of covariance
    `cov` (S, S) and sensitivity `J` (S, P), with `fisher`'s correction for a noisy J: std
    (P,) and correlation (P, P) of the inverse Fisher matrix over the combinations that carry
    information (eigenvalues above 1e-12 of the largest), in the units of J's columns. A
    parameter with more than UNDETERMINED_SHARE of its unit vector in the other combinations
    (a component above 0.1) is undetermined: std inf, its correlations NaN."""
    F = fisher(J, cov, j_noise_cov)
    P = F.shape[0]
    lam, V = np.linalg.eigh(0.5 * (F + F.T))
    good = lam > lam.max() * 1e-12 if lam.max() > 0 else np.zeros(P, bool)
    inv = (V[:, good] / lam[good]) @ V[:, good].T
    undetermined = (V[:, ~good] ** 2).sum(axis=1) > UNDETERMINED_SHARE
    sd = np.sqrt(np.maximum(np.diag(inv), 0.0))
    sd[undetermined | (sd == 0)] = np.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = inv / np.outer(sd, sd)
    corr[~np.isfinite(sd), :] = np.nan
    corr[:, ~np.isfinite(sd)] = np.nan
    return sd, corr


def within_probability(std: np.ndarray, tol: float) -> np.ndarray:
    """P(|e| < tol) for normal errors e of zero mean and `std` (same units as tol)."""
    return np.array([(1.0 if sd == 0 else erf(tol / (sd * sqrt(2.0)))) if np.isfinite(sd)
                     else 0.0 for sd in np.atleast_1d(np.asarray(std, np.float64))])


def run_count(n_params: int, samples: int) -> int:
    """Forward runs of `sample`: 2K around the point and K at each of the 2P differences."""
    return 2 * (n_params + 1) * samples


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
              samples: int, step: float, shrink: float | None = SHRINK) -> list[dict[str, Any]]:
    """Per window (whole curve; up to the peaks) the bound of `sample`'s runs (`samples` K per
    difference, latent `step` h): std, 3-sigma half-width and relative std of each parameter
    (user units), the correlation and its largest entry. shrink None: the noise alone (a curve
    the model reproduces exactly). The differences' noise, R / (2 K h^2) per column with R the
    realization covariance of the centre runs, is removed from the Fisher matrix (`fisher`)."""
    if not noise_mpa > 0:
        raise ValueError(f"--noise-mpa = {noise_mpa} is out of range: allowed > 0 (MPa)")
    z = np.asarray(z, np.float64)
    P = z.size
    cov = (noise_mpa**2 * np.eye(J.shape[0]) if shrink is None
           else realization_covariance(centre_mpa, noise_mpa, shrink))
    j_noise = np.atleast_2d(np.cov(centre_mpa, rowvar=False, ddof=1)) / (2.0 * samples * step**2)
    x = np.asarray(problem.values(z), np.float64)
    slope = np.asarray(transforms.latent_slope(problem.specs, z), np.float64)
    pre = realization.pre_peak(problem)
    windows = []
    for name, mask in (("whole curve", np.ones_like(pre)), ("up to the peak", pre)):
        sd_z, corr = bound(J[mask], cov[np.ix_(mask, mask)], j_noise[np.ix_(mask, mask)])
        sd = slope * sd_z
        off = np.abs(corr - np.eye(P))[~np.eye(P, dtype=bool)]
        windows.append({"window": name, "stations": int(mask.sum()),
                        "std": [_finite(v) for v in sd],
                        "half_width_3sigma": [_finite(3 * v) for v in sd],
                        "rel_std": [_finite(v / abs(xi)) if xi else None
                                    for v, xi in zip(sd, x, strict=True)],
                        "correlation": [[_finite(v) for v in row] for row in corr],
                        "max_abs_correlation": float(np.nanmax(off)) if np.isfinite(off).any()
                        else None})
    return windows


def measure(problem, z, samples: int, noise_mpa: float, step: float = DEFAULT_STEP,
            seed: int = 0, workers: int = 1) -> dict[str, Any]:
    """The bound at latent z of `problem` (a fit problem or a joint one): `sample`, then
    `summarise` with the realization covariance shrunk by SHRINK."""
    centre, J = sample(problem, z, samples, step, seed, workers)
    return {"samples": int(samples), "step_latent": float(step), "noise_MPa": float(noise_mpa),
            "runs": run_count(J.shape[1], samples),
            "at": dict(zip(problem.names, np.asarray(problem.values(z)).tolist(), strict=True)),
            "realization_std_post_peak_MPa": realization.post_peak_std(problem, centre),
            "windows": summarise(problem, z, centre, J, noise_mpa, samples, step)}


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def from_args(args, problem, z, workers: int) -> dict[str, Any] | None:
    """`rocksph calibrate --information K` (with --noise-mpa): `measure` at the fit; None
    when off."""
    if not args.information:
        return None
    print(f"information bound: {run_count(len(problem.names), args.information)} forward runs")
    return measure(problem, z, args.information, args.noise_mpa, seed=args.seed,
                   workers=workers)


def format_lines(rec: dict[str, Any], specs) -> list[str]:
    """The report's lines of a `measure` record (specs: the fitted ParamSpecs)."""
    lines = [f"information bound (Cramer-Rao; the curve's trend from the mean of "
             f"{rec['samples']} realizations at +-{rec['step_latent']:g} latent, noise "
             f"{rec['noise_MPa']:g} MPa plus the realization spread, "
             f"{rec['realization_std_post_peak_MPa']:.3g} MPa RMS past the peak; "
             f"{rec['runs']} runs): the least uncertainty any unbiased estimate from the measured "
             "curve(s) can have near the fit"]
    for w in rec["windows"]:
        cells = []
        for s, hw, rel in zip(specs, w["half_width_3sigma"], w["rel_std"], strict=True):
            if hw is None:
                cells.append(f"{s.name} undetermined")
            else:
                pct = "" if rel is None else f" ({100 * rel:.3g} % std)"
                unit = f" {s.unit}" if s.unit not in ("", "1") else ""
                cells.append(f"{s.name} +-{hw:.4g}{unit}{pct}")
        top = w["max_abs_correlation"]
        lines.append(f"  {w['window']} ({w['stations']} stations, 3 sigma): " + "; ".join(cells)
                     + ("" if top is None else f"; largest correlation {top:.3f}"))
    return lines
