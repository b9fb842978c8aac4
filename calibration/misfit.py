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

The test cannot see a local minimum whose misfit happens to pass it: a fit of the joint
two-rate twin (docs/calibration.md) ended at reduced chi^2 1.41 (60 dof), chi^2 +33 above the
truth's, with intervals that excluded it. Restarts can (`rocksph calibrate --multi-start K
--noise-mpa`): they go on until two fits that pass the test `agree`, chi^2 within AGREE_DCHI2
= 9 of each other (the report's 3-sigma likelihood-ratio level: the two fit the curve equally
well, and the report's "another minimum" check then asks whether their parameters lie in each
other's intervals). A best fit that no other restart confirms gets a warning (`confirmation`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from calibration import report

__all__ = ["REDCHI_MAX", "AGREE_DCHI2", "ADVICE", "noise_check", "statistics", "agree",
           "confirmation", "residuals_mpa", "at", "restart_rule"]

REDCHI_MAX = 1.5
AGREE_DCHI2 = 9.0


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


ADVICE = "try --screen 8 or --multi-start 4"


def noise_check(rep: dict[str, Any], residuals_mpa: Sequence[np.ndarray], noise_mpa: float,
                n_params: int, advice: str = ADVICE,
                stats: dict[str, Any] | None = None) -> dict[str, Any]:
    """Test the station residuals (one (n_k,) array per curve, MPa) against `noise_mpa`; on
    failure add a warning ending in `advice` and set every std / interval of `rep` (the
    `report.uncertainty` dict, changed in place) to None. `stats`: their `statistics`, if
    already computed. Returns the record stored as rep["misfit"]."""
    out = statistics(residuals_mpa, noise_mpa, n_params) if stats is None else stats
    rms, chi2, dof = out["rms_misfit_MPa"], out["chi2"], out["dof"]
    rep["misfit"] = out
    if not out["consistent"]:
        rep["warnings"].append(
            f"station RMS misfit {rms:.3g} MPa is {rms / noise_mpa:.3g} x the stated noise "
            f"{noise_mpa:.3g} MPa (reduced chi^2 {chi2 / dof:.3g} > {REDCHI_MAX:g} at that "
            "noise): a local minimum, or a model that cannot follow this curve; every interval "
            f"is reported unbounded (they would describe this basin only); {advice}")
        for i in range(len(rep["std"])):
            report.unbound(rep, i, "misfit > noise")
    return out


def _passing(stats: Sequence[dict[str, Any]]) -> list[float]:
    return sorted(s["chi2"] for s in stats if s["consistent"])


def agree(stats: Sequence[dict[str, Any]]) -> bool:
    """True when the two lowest chi^2 among the fits that pass the noise test (`statistics`
    of each fit) lie within AGREE_DCHI2 of each other: the best fit is confirmed."""
    ok = _passing(stats)
    return len(ok) >= 2 and ok[1] - ok[0] <= AGREE_DCHI2


def confirmation(stats: Sequence[dict[str, Any]]) -> str | None:
    """The warning for restarts (two or more fits' `statistics`) that did not confirm their
    best fit; None when they agree or there was one fit only."""
    if len(stats) < 2 or agree(stats):
        return None
    ok = _passing(stats)
    if not ok:
        return None  # every fit fails the noise test: noise_check already unbounds all
    other = (f"the next lowest that does is {ok[1] - ok[0]:+.3g} above it" if len(ok) > 1
             else "no other restart reaches the stated noise")
    return (f"restarts: {len(stats)} fits, and none confirms the best one (chi^2 {ok[0]:.4g} "
            f"at the stated noise; {other}, agreement needs <= {AGREE_DCHI2:g}): it may not "
            "be the global minimum and its intervals describe its own basin; raise "
            "--multi-start")


def residuals_mpa(parts, stresses_pa) -> list[np.ndarray]:
    """Station residuals (MPa), simulated minus measured, of each curve's station stress (Pa;
    `parts`: the fit's `calibration.parts` curves)."""
    return [(y - p.station_stress) / 1e6 for y, p in zip(stresses_pa, parts, strict=True)]


def at(parts, z, noise_mpa: float) -> dict[str, Any]:
    """`statistics` of the fit's curves at latent z (one forward run per curve)."""
    r = residuals_mpa(parts, [p.problem.stress(z) for p in parts])
    return statistics(r, noise_mpa, len(parts[0].problem.names))


def restart_rule(parts, noise_mpa: float) -> tuple[Callable[[list], bool], list[dict]]:
    """The rule that ends the restarts (`agree`) on each new fit's `statistics` (FitResults in
    order), and the list it fills with them."""
    stats: list[dict] = []

    def stop(results) -> bool:
        stats.append(at(parts, results[-1].z, noise_mpa))
        return agree(stats)

    return stop, stats
