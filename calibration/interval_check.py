"""Does the loss agree with the Laplace interval it came from? (every `rocksph calibrate` fit)

A Laplace interval is the width of the local quadratic model of the loss, built from the
residual Jacobian J at the fit. Past a curve's main drop that model can be false on the scale of
its own interval: the curve there is a sequence of crack events, and on a scene with many (the
~800-particle twin of docs/calibration.md) a 0.1 % change of the cohesion moves the stations
past the drop by ~0.2 MPa, a new sequence rather than a shifted one. The exact derivative is
then the slope of the nearest event, J is 10^2-10^3 x steeper than the loss, and the interval is
the width of one narrow pit among many: it excluded the truth at fits whose loss was as low as
the truth's neighbourhood's.

The check: for each parameter with an interval, the loss at both ends (the others held at the
fit; 2 forward runs per parameter), its rise in the report's chi^2 scale

    actual = (chi^2(end) - chi^2) / covariance_scale

against the rise the same quadratic model predicts for that move d (latent):

    model = (2 r.J d + |J d|^2) / covariance_scale.

For a linear model the two are equal (and both >= level^2, the interval being marginal and the
others held). The parameter is flagged and reported unbounded where, at either end,

* `actual < CURVATURE_FRACTION level^2` ("interval too narrow": the loss barely rises), or
* `actual < model / MODEL_RATIO` ("quadratic model fails": the Jacobian is much steeper than
  the loss).

A loss that rises *more* than its model (an interval wider than the loss allows) is
conservative and is kept. Measured (docs/calibration.md "Intervals against the loss"): on the
tiny twin's fits actual / model is 0.64-2.4 at both ends of every interval; at the ~800 twin's
fits 0.002-0.05.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from calibration import report

__all__ = ["CURVATURE_FRACTION", "MODEL_RATIO", "check_intervals"]

CURVATURE_FRACTION = 0.25  # of level^2: the least rise at an interval's end
MODEL_RATIO = 4.0  # the quadratic model may overstate the rise by at most this factor


def _rises(problem, z: np.ndarray, i: int, iv: list[float], r: np.ndarray, Jz: np.ndarray,
           chi2: float, scale: float) -> tuple[list[float], list[float]]:
    """(actual, model) chi^2 rises at both ends of interval `iv` of parameter i."""
    actual, model = [], []
    for end in iv:
        x = problem.values(z).copy()
        x[i] = end
        zi = problem.latent(x)
        jd = Jz @ (zi - z)
        actual.append((float(np.sum(problem.residuals(zi) ** 2)) - chi2) / scale)
        model.append(float(2.0 * r @ jd + jd @ jd) / scale)
    return actual, model


def check_intervals(problem, z, rep: dict[str, Any], r: np.ndarray, Jz: np.ndarray) -> None:
    """Test each interval of `rep` (`report.uncertainty`'s dict at latent z, built from
    residuals r (M,) and dr/dz Jz (M, P)) against the loss of `problem` (anything with
    `values`, `latent` and `residuals`); flags and unbounds in place and records
    rep["interval_check"][name] = {interval, delta_chi2, delta_chi2_model, expected_at_least}.
    """
    z = np.asarray(z, np.float64)
    r, Jz = np.asarray(r, np.float64), np.asarray(Jz, np.float64)
    level2, scale, chi2 = rep["level"] ** 2, rep["covariance_scale"], rep["chi2"]
    rep["interval_check"] = {}
    for i, (name, iv) in enumerate(zip(rep["names"], list(rep["interval"]), strict=True)):
        if iv is None:
            continue
        actual, model = _rises(problem, z, i, iv, r, Jz, chi2, scale)
        rep["interval_check"][name] = {"interval": iv, "delta_chi2": actual,
                                       "delta_chi2_model": model, "expected_at_least": level2}
        where = (f"at an end of its {rep['level']:g}-sigma Laplace interval "
                 f"[{iv[0]:.5g}, {iv[1]:.5g}]")
        k = int(np.argmin(np.array(actual) - np.array(model) / MODEL_RATIO))
        if min(actual) < CURVATURE_FRACTION * level2:
            report.unbound(rep, i, "interval too narrow")
            rep["warnings"].append(
                f"{name}: chi^2 rises by only {min(actual):.3g} (expected >= {level2:g}) {where}: "
                "the Jacobian is steeper than the loss (post-peak cracking); reported unbounded, "
                "see --profile")
        elif actual[k] < model[k] / MODEL_RATIO:
            report.unbound(rep, i, "quadratic model fails")
            rep["warnings"].append(
                f"{name}: chi^2 rises by {actual[k]:.3g} {where}, where the quadratic model of "
                f"the interval predicts {model[k]:.3g} (> {MODEL_RATIO:g} x): the Jacobian is "
                "steeper than the loss (past the drop, the slope of the nearest crack event), so "
                "the interval is the width of one narrow pit; reported unbounded, see --profile")
