"""Is the fit's misfit what the measurement noise allows? (`rocksph calibrate --noise-mpa`)

A fit that ends in a local minimum can look converged and carry tight, self-consistent Laplace
intervals that exclude the truth: the intervals describe the basin the fit is in. The only
test that sees this from one fit is the misfit against the measurement noise: with station
residuals r_i (MPa, fitted minus measured) and a stated noise sigma (MPa, per point),

    chi2 = sum_i (r_i / sigma)^2,   dof = n_stations - n_parameters,

and chi2 / dof ~ 1 +- sqrt(2 / dof) at the global minimum of a model that can follow the
curve. Above REDCHI_MAX the fit did not reach the curve's noise level: a local minimum or a
model that cannot follow this curve. The report then says so and reports every interval
unbounded (flag "misfit > noise"). REDCHI_MAX = 1.5 is exceeded by chance with probability
0.04 at 28 degrees of freedom (32 stations, 4 parameters), less where the stations' noise is
below the stated one (stations interpolated between noisy points). It was lowered from 2 after
two local minima of the tiny twin (benchmarks/calibration.py) ended at 1.67 and 1.88 with
intervals that excluded the truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from calibration import report

__all__ = ["REDCHI_MAX", "noise_check", "statistics"]

REDCHI_MAX = 1.5


def statistics(residuals_mpa: Sequence[np.ndarray], noise_mpa: float,
               n_params: int) -> dict[str, Any]:
    """chi^2, dof, reduced chi^2, RMS misfit (MPa) of the station residuals (one (n_k,) array
    per curve, MPa) at the stated noise, and whether the reduced chi^2 is <= REDCHI_MAX."""
    r = np.concatenate([np.asarray(x, np.float64).ravel() for x in residuals_mpa])
    dof = max(r.size - n_params, 1)
    chi2 = float(np.sum((r / noise_mpa) ** 2))
    return {"noise_MPa": float(noise_mpa), "rms_misfit_MPa": float(np.sqrt(np.mean(r**2))),
            "chi2": chi2, "dof": dof, "redchi": chi2 / dof, "redchi_max": REDCHI_MAX,
            "consistent": chi2 / dof <= REDCHI_MAX}


def noise_check(rep: dict[str, Any], residuals_mpa: Sequence[np.ndarray], noise_mpa: float,
                n_params: int) -> dict[str, Any]:
    """Test the station residuals (one (n_k,) array per curve, MPa) against `noise_mpa`; on
    failure add a warning and set every std / interval of `rep` (the `report.uncertainty`
    dict, changed in place) to None. Returns the record stored as rep["misfit"]."""
    out = statistics(residuals_mpa, noise_mpa, n_params)
    rms, chi2, dof = out["rms_misfit_MPa"], out["chi2"], out["dof"]
    rep["misfit"] = out
    if not out["consistent"]:
        rep["warnings"].append(
            f"station RMS misfit {rms:.3g} MPa is {rms / noise_mpa:.3g} x the stated noise "
            f"{noise_mpa:.3g} MPa (reduced chi^2 {chi2 / dof:.3g} > {REDCHI_MAX:g} at that "
            "noise): a local minimum, or a model that cannot follow this curve; every interval "
            "is reported unbounded (they would describe this basin only); try --screen 8 or "
            "--multi-start 4")
        for i in range(len(rep["std"])):
            report.unbound(rep, i, "misfit > noise")
    return out
