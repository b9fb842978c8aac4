"""Profile of the worst-determined parameter: refit the others with it pinned on a grid.

The Laplace interval (report.py) reads the curvature at the optimum; where the loss is not
quadratic (a valley that bends, a parameter the data bound on one side only) it can be too
narrow or too wide. The profile answers without that assumption: for each pinned latent value
z_k = z*_k + d the other parameters are refitted (Levenberg-Marquardt from the optimum, a few
iterations), and

    delta(d) = (chi^2_min(d) - chi^2_min) / s^2,    s^2 = chi^2_min / dof   (reduced chi^2)

is compared with level^2 (level 3: a 3-sigma interval). The interval ends are interpolated
linearly in sqrt(delta) (linear in d for a quadratic profile) between the grid points where
it crosses `level`; an end that the grid never crosses is unbounded (None) and says so. For
a linear model the profile interval is the Laplace interval exactly
(tests/test_calibration_profile.py).

`Pinned` is the problem with one parameter held: the same interface as `problem.Problem`
(names, dtype, values, residuals, outputs_jacobian, loss_and_grad), so `fit.fit` runs on it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["Pinned", "profile", "points", "worst_parameter", "format_profile", "DEFAULT_OFFSETS",
           "DEFAULT_STEPS", "REFIT_ITERATIONS"]

# latent steps of the pinned parameter, each side (a latent unit is ~ a relative change for
# log-scaled parameters): 2.5 % ... 40 %
DEFAULT_STEPS = (0.025, 0.05, 0.1, 0.2, 0.4)
DEFAULT_OFFSETS = tuple(sg * d for d in DEFAULT_STEPS for sg in (-1, 1))
REFIT_ITERATIONS = 6  # LM iterations of each refit (started from the optimum's others)


@dataclasses.dataclass(frozen=True, eq=False)
class Pinned:
    """`problem` with parameter `index` held at latent value `z_pinned`."""

    problem: Any
    index: int
    z_pinned: float

    def full(self, z) -> np.ndarray:
        return np.insert(np.asarray(z, np.float64), self.index, self.z_pinned)

    @property
    def names(self) -> list[str]:
        return [n for i, n in enumerate(self.problem.names) if i != self.index]

    @property
    def dtype(self):
        return self.problem.dtype

    def values(self, z) -> np.ndarray:
        return np.delete(self.problem.values(self.full(z)), self.index)

    def residuals(self, z) -> np.ndarray:
        return self.problem.residuals(self.full(z))

    def outputs_jacobian(self, z, mode=None):
        r, Jr, y, Js = self.problem.outputs_jacobian(self.full(z), mode)
        return r, np.delete(Jr, self.index, axis=1), y, np.delete(Js, self.index, axis=1)

    def loss_and_grad(self, z):
        loss, g, y = self.problem.loss_and_grad(self.full(z))
        return loss, np.delete(g, self.index), y


def worst_parameter(report: dict[str, Any]) -> int:
    """Index of the worst-determined parameter of a `report.uncertainty` result: the first
    flagged one (unbounded interval), else the largest relative standard deviation."""
    for i, flags in enumerate(report["flags"]):
        if flags:
            return i
    rel = [s / abs(v) if s is not None and v else math.inf
           for s, v in zip(report["std"], report["values"], strict=True)]
    return int(np.argmax(rel))


def _crossing(d: np.ndarray, delta: np.ndarray, level: float) -> float | None:
    """Offset where sqrt(delta) first reaches `level` walking out from 0 along d (sorted by
    |d|, one side), linear in sqrt(delta); None when it never does."""
    prev_d, prev = 0.0, 0.0
    for di, vi in zip(d, np.sqrt(np.maximum(delta, 0.0)), strict=True):
        if vi >= level:
            return prev_d + (level - prev) / (vi - prev) * (di - prev_d) if vi > prev else di
        prev_d, prev = di, max(vi, prev)
    return None


def profile(problem, z_best: np.ndarray, index: int, chi2_min: float, dof: int, *,
            offsets: Sequence[float] = DEFAULT_OFFSETS, level: float = 3.0,
            iterations: int = REFIT_ITERATIONS, scale: float | None = None) -> dict[str, Any]:
    """Profile of parameter `index` around the optimum `z_best` (latent) of `problem`.

    chi2_min, dof: the optimum's chi^2 (sum of squared residuals) and degrees of freedom.
    `scale`: s^2 of delta (default chi2_min / dof; residuals already in units of their noise
    model's sigma: max(1, chi2_min / dof), the report's `covariance_scale`). A one-parameter
    problem has nothing to refit: its profile is chi^2 itself on the grid.
    Returns (JSON-ready): name, the pinned parameter's values (user units), offsets
    (latent), chi2, delta (see the module doc), the others' refitted values, statuses, and
    interval ([lo, hi] in user units, None at an unbounded end), unbounded (bool), level.
    """
    from calibration import fit

    z_best = np.asarray(z_best, np.float64)
    s2 = max(chi2_min / max(dof, 1) if scale is None else scale, 1e-300)
    rows = []
    for d in sorted(float(o) for o in offsets):
        pinned = Pinned(problem, index, float(z_best[index] + d))
        if z_best.size == 1:
            z_full = pinned.full(np.zeros(0))
            loss, others, status = float(np.sum(problem.residuals(z_full) ** 2)), [], "evaluated"
        else:
            res = fit.fit(pinned, np.delete(z_best, index), method="lm", iterations=iterations)
            z_full = pinned.full(res.z)
            loss, others, status = float(res.loss), res.values.tolist(), res.status
        rows.append({"offset": d, "value": float(problem.values(z_full)[index]),
                     "chi2": loss, "delta": (loss - chi2_min) / s2, "others": others,
                     "status": status})
    d = np.array([r["offset"] for r in rows])
    delta = np.array([r["delta"] for r in rows])
    ends = []
    for side in (-1, 1):
        keep = np.sign(d) == side
        order = np.argsort(np.abs(d[keep]))
        cross = _crossing(d[keep][order], delta[keep][order], level)
        if cross is None:
            ends.append(None)
            continue
        z_end = z_best.copy()
        z_end[index] += cross
        ends.append(float(problem.values(z_end)[index]))
    lo, hi = (sorted(ends) if None not in ends else ends)
    return {"name": problem.names[index], "index": int(index), "level": level,
            "best": float(problem.values(z_best)[index]), "rows": rows,
            "interval": [lo, hi], "unbounded": None in ends}


def points(prof: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The profile's refitted points: values (R, P) in user units (the pinned value at its
    index among the others) and their chi^2 (R,), for `report.other_minima`."""
    i = prof["index"]
    vals = [[*r["others"][:i], r["value"], *r["others"][i:]] for r in prof["rows"]]
    return np.asarray(vals, np.float64), np.asarray([r["chi2"] for r in prof["rows"]])


def format_profile(prof: dict[str, Any], unit: str = "") -> list[str]:
    """Lines of a profile table for the CLI and report.txt."""
    lines = [f"profile of {prof['name']} (others refitted; delta = dchi^2 / s^2, "
             f"{prof['level']:g}-sigma where delta = {prof['level'] ** 2:g}):",
             f"  {'value':>12} {'delta':>10}  status"]
    for r in prof["rows"]:
        lines.append(f"  {r['value']:>12.6g} {r['delta']:>10.3g}  {r['status']}")
    lo, hi = prof["interval"]
    text = lambda v: "unbounded" if v is None else f"{v:.6g}"  # noqa: E731
    lines.append(f"  profile interval: [{text(lo)}, {text(hi)}] {unit}".rstrip())
    if prof["unbounded"]:
        lines.append(f"  warning: the profile of {prof['name']} does not reach "
                     f"{prof['level']:g} sigma within the grid: its interval is unbounded")
    return lines
