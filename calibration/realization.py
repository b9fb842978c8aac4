"""Is the misfit the model's own crack sequence? (`rocksph calibrate --noise-mpa S`, a fit that
fails the misfit test; `--realization K`), and a search objective that averages over such
realizations (`--search-realizations K`).

Past a curve's main drop a scene with many crack events gives a curve that is one realization
of a crack sequence: a 0.1 % change of any parameter replaces it by another (on the
~800-particle twin of docs/calibration.md the stations past the drop move by 0.11-0.16 MPa RMS,
before the peak by 0.002 MPa). Such a model cannot follow one measured curve past the drop to
the measurement noise, wherever its parameters are, and one forward run per point cannot rank
nearby points: more starts or iterations do not help. The misfit test (calibration/misfit.py)
alone would call that "a local minimum".

When the fit fails the misfit test, K forward runs at seeded random latent offsets of norm
RADIUS (~0.1 % of each parameter) around it measure the spread: per station the std over the K
runs (MPa, ddof 1), summarised before and after each curve's measured peak. Where the RMS spread
after the peak exceeds the stated noise, the warning says so with the misfit expected from noise
and spread together,

    floor = sqrt(noise^2 + mean_i spread_i^2)   (MPa, over all stations),

and the samples' own RMS misfits; the intervals stay unbounded (the misfit test's verdict is
not changed). Recorded in fit.json `report.misfit.realization`.

`mean_loss(problem, z, K)` is the search's objective with `--search-realizations K`: the loss
of the mean station curve over K runs at the same seeded offsets of norm RADIUS around z
(common offsets for every point, so that two points are compared through the same K
perturbations). Measured on the ~800-particle twin (docs/calibration.md) the mean ranks points
that one run cannot (the truth's mean-curve loss is 1.7-2.2 x below the one-run fits'), but as
the search's objective (K = 4, 20 generations) it did not bring cohesion and the softening
threshold within 5 % from the two starts tried: off by default.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from calibration import search

__all__ = ["RADIUS", "DEFAULT_SAMPLES", "ADVICE", "stresses", "pre_peak", "post_peak_std",
           "offsets", "spread", "mean_loss", "dominates", "record", "note"]

RADIUS = 0.002  # latent norm of the offsets: ~0.1 % of each parameter of a log-scaled one
DEFAULT_SAMPLES = 8
# the misfit test's advice when the spread explains the misfit (in place of more starts)
ADVICE = "see the realization warning: more starts will not remove this misfit"


def stresses(problem, z: np.ndarray) -> np.ndarray:
    """Station stress (S_total,) Pa of every curve of `problem` at z, concatenated."""
    return np.concatenate([np.asarray(p.stress(z), np.float64) for p in problem.problems])


def pre_peak(problem) -> np.ndarray:
    """(S_total,) True at the stations up to each curve's measured peak, of every curve of
    `problem` in order."""
    return np.concatenate([np.arange(p.stations.n) <= int(np.argmax(np.asarray(p.target.stress)))
                           for p in problem.problems])


def post_peak_std(problem, runs_mpa: np.ndarray) -> float:
    """RMS over the stations past each measured peak of the std (ddof 1, MPa) of the runs'
    station stress `runs_mpa` (K, S_total); 0 where no station lies past a peak."""
    post = ~pre_peak(problem)
    if not post.any():
        return 0.0
    return float(np.sqrt(np.mean(np.var(np.asarray(runs_mpa)[:, post], axis=0, ddof=1))))


def offsets(n_params: int, samples: int, radius: float = RADIUS, seed: int = 0) -> np.ndarray:
    """(samples, n_params) seeded random latent offsets, each of norm `radius`."""
    dirs = np.random.default_rng(seed).standard_normal((samples, n_params))
    return dirs * (radius / np.linalg.norm(dirs, axis=1, keepdims=True))


def spread(problem, z, samples: int = DEFAULT_SAMPLES, radius: float = RADIUS, seed: int = 0,
           workers: int = 1) -> dict[str, Any]:
    """Station spread (MPa) over `samples` runs at seeded latent offsets of norm `radius`
    around z, and each sample's RMS station misfit (MPa) against the measured curves."""
    if samples < 2:
        raise ValueError(f"--realization = {samples} is out of range: allowed 0 (off) or >= 2")
    z = np.asarray(z, np.float64)
    dirs = offsets(z.size, samples, radius, seed)
    ys = np.array(search.run_all(lambda zk: stresses(problem, zk), list(z + dirs), workers))
    meas = np.concatenate([np.asarray(p.target.stress, np.float64) for p in problem.problems])
    post = ~pre_peak(problem)
    sd = np.std(ys, axis=0, ddof=1) / 1e6
    return {"samples": int(samples), "radius_latent": float(radius), "seed": int(seed),
            "station_std_MPa": sd.tolist(),
            "std_pre_peak_MPa": float(np.sqrt(np.mean(sd[~post] ** 2))) if (~post).any() else 0.0,
            "std_post_peak_MPa": post_peak_std(problem, ys / 1e6),
            "std_max_MPa": float(sd.max()),
            "rms_misfit_samples_MPa": (np.sqrt(np.mean((ys - meas) ** 2, axis=1)) / 1e6).tolist()}


def mean_loss(problem, z, samples: int, radius: float = RADIUS, seed: int = 0) -> float:
    """Sum over the curves of `problem` of the squared residuals of each curve's mean station
    stress over `samples` runs at z + `offsets(P, samples, radius, seed)` (one after another:
    the search runs its samples `--workers` at a time)."""
    if samples < 2:
        raise ValueError(f"--search-realizations = {samples} is out of range: allowed 0 (off) "
                         "or >= 2")
    z = np.asarray(z, np.float64)
    zs = z + offsets(z.size, samples, radius, seed)
    total = 0.0
    for part in problem.problems:
        mean = np.mean([np.asarray(part.stress(zk), np.float64) for zk in zs], axis=0)
        total += float(np.sum(part.residuals_of(mean) ** 2))
    return total


def dominates(spread_: dict[str, Any], noise_mpa: float) -> bool:
    """True where the RMS spread after the peak exceeds the stated noise (MPa)."""
    return spread_["std_post_peak_MPa"] > noise_mpa


def record(misfit: dict[str, Any], spread_: dict[str, Any]) -> None:
    """Store `spread_` and the misfit floor sqrt(noise^2 + mean spread^2) (MPa) in
    misfit['realization'] (`misfit` the `misfit.statistics` dict of the fit, in place)."""
    sd = np.asarray(spread_["station_std_MPa"])
    floor = float(np.sqrt(misfit["noise_MPa"] ** 2 + np.mean(sd**2)))
    misfit["realization"] = {**spread_, "expected_floor_MPa": floor}


def note(misfit: dict[str, Any]) -> str:
    """The warning for a fit that failed the misfit test and whose `record`ed spread
    `dominates` the noise."""
    spread_ = misfit["realization"]
    noise, floor = misfit["noise_MPa"], spread_["expected_floor_MPa"]
    rms = spread_["rms_misfit_samples_MPa"]
    return (f"realization: {spread_['samples']} runs at random ~0.1 % changes of the fitted "
            f"parameters move the stations after the peak by {spread_['std_post_peak_MPa']:.3g} "
            f"MPa RMS (up to {spread_['std_max_MPa']:.3g}; before it "
            f"{spread_['std_pre_peak_MPa']:.3g}), more than the stated noise {noise:.3g} MPa: "
            "past the drop the simulated curve is one realization of a crack sequence, so its "
            f"misfit to one measured curve (another realization) is expected near {floor:.3g} "
            f"MPa even at the right parameters (these runs: {min(rms):.3g}-{max(rms):.3g} MPa "
            f"against the fit's {misfit['rms_misfit_MPa']:.3g}), and one run per point cannot "
            "rank nearby fits; more starts will not remove it. The intervals stay unbounded; "
            "the part before the "
            "peak is reproducible, and several curves fitted together (--joint) carry more "
            "than one realization; --information K bounds what this curve itself determines")
