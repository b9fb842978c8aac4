"""A scan of the worst-determined parameter after a fit that misses the stated noise
(`rocksph calibrate --noise-mpa S`, `--scan K`).

A fit that fails the misfit test (calibration/misfit.py: reduced chi^2 at the stated noise
above 1.5) is not at the truth's minimum, or its model cannot follow the curve. Measured on
the joint two-rate ~800-particle twin (docs/calibration.md, "The ~800-particle twin at two
rates"): once the search has fixed the tensile strength within 1 %, the loss along m has the
truth's basin narrower than +-2.8 % and a shelf at m +20-45 % on which Levenberg-Marquardt
stalls; a local method never leaves the shelf, and a search sampling at the scale of its
spread does not see a pit that narrow. A grid does:

* the parameter k the fit determines worst: the largest latent standard deviation of the
  Gauss-Newton covariance (J^T J)^-1 at the fit (`worst_latent`; its ranking does not depend
  on the noise level);
* 2K + 1 latent values of z_k, `step` apart (0.02 ~ 2 % of a log-like parameter) and centred
  on the fit, the others held; one forward run each (`workers` at once), in the search's
  precision;
* where a grid point's loss is below the centre's, a fit from the lowest one (the fit's own
  method and precision); the lower of the two fits is kept (`Fits.best`); the refit is
  recorded in the scan's record, not among `Fits.results` (the restarts).

The scan costs 2K forward runs (all curves) plus the refit; it runs only when the best fit
fails the misfit test, so a fit that reaches the stated noise is never moved by it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["DEFAULT_POINTS", "DEFAULT_STEP", "worst_latent", "scan", "rescue", "note"]

DEFAULT_POINTS = 25  # grid points each side: +-0.5 latent (m from +45 % back to the truth)
DEFAULT_STEP = 0.02  # latent; the basin measured along m is +-2.8 % wide


def worst_latent(J: np.ndarray) -> int:
    """Index of the column of J (N, P) with the largest latent variance
    sum_i V_ki^2 / s_i^2 of the Gauss-Newton covariance (J = U S V^T; a singular value below
    1e-12 of the largest counts as 1e-12 of it: that direction is the worst)."""
    J = np.asarray(J, np.float64)
    _, s, vt = np.linalg.svd(J, full_matrices=False)
    s = np.maximum(s, 1e-12 * max(float(s[0]), np.finfo(np.float64).tiny))
    return int(np.argmax(np.sum((vt / s[:, None]) ** 2, axis=0)))


def scan(loss: Callable[[np.ndarray], float], z: np.ndarray, index: int, *,
         points: int = DEFAULT_POINTS, step: float = DEFAULT_STEP,
         workers: int = 1) -> dict[str, Any]:
    """`loss` (latent (P,) -> float) at z with z[index] moved by the offsets
    step * (-points .. points): {"index", "offsets" (2 points + 1,), "losses", "points" (the
    latent grid, 2 points + 1 arrays (P,))}."""
    from calibration import search

    offsets = step * np.arange(-points, points + 1, dtype=np.float64)
    zs = []
    for d in offsets:
        zi = np.asarray(z, np.float64).copy()
        zi[index] += d
        zs.append(zi)
    losses = search.evaluate(loss, zs, workers)
    return {"index": int(index), "offsets": offsets.tolist(), "losses": losses,
            "points": zs}


def rescue(problem, fits, refit: Callable[[np.ndarray], Any], *, points: int = DEFAULT_POINTS,
           step: float = DEFAULT_STEP, workers: int = 1, scan_problem=None):
    """The scan of the module docstring around `fits.best` (a `starts.Fits`) of `problem`;
    `refit(z0)` is the fit from a start (its FitResult); the scan's runs are those of
    `scan_problem` (default `problem`). Returns `fits` with the refit added where it is
    lower (as `best`; `results` stay the fits before it) and `scan` = the record (fit.json
    `scan`: the parameter, grid values and losses, the refit and which one was kept)."""
    best = fits.best
    _, J, _, _ = problem.outputs_jacobian(best.z)
    k = worst_latent(J)
    low = problem if scan_problem is None else scan_problem
    rec = scan(lambda z: float(np.sum(low.residuals(z) ** 2)), best.z, k, points=points,
               step=step, workers=workers)
    zs = rec.pop("points")
    vals = np.stack([problem.values(z) for z in zs])
    j = int(np.nanargmin(np.where(np.isfinite(rec["losses"]), rec["losses"], np.nan)))
    name = problem.names[k]
    rec.update(name=name, values=vals[:, k].tolist(), dtype=str(np.dtype(low.dtype)),
               refit=None, kept="fit")
    print(f"scan of {name} (the worst-determined): {len(zs)} runs, {name} "
          f"{vals[0, k]:.5g} .. {vals[-1, k]:.5g}; lowest loss {rec['losses'][j]:.4e} at "
          f"{vals[j, k]:.5g} (the fit's {rec['losses'][points]:.4e})", flush=True)
    values = np.concatenate([fits.values, vals])
    losses = np.concatenate([fits.losses, np.asarray(rec["losses"], np.float64)])
    if j == points or not rec["losses"][j] < rec["losses"][points]:
        print("scan: the fit is the grid's lowest point; kept")
        return fits._replace(values=values, losses=losses, scan=rec)
    res = refit(zs[j])
    rec["refit"] = {"start": dict(zip(problem.names, vals[j].tolist(), strict=True)),
                    "parameters": dict(zip(problem.names, res.values.tolist(), strict=True)),
                    "loss": res.loss, "status": res.status, "iterations": res.iterations}
    hist = np.asarray(res.history["values"], np.float64).reshape(-1, len(problem.names))
    values = np.concatenate([values, hist])
    losses = np.concatenate([losses, np.asarray(res.history["loss"], np.float64)])
    kept = res.loss < best.loss
    rec["kept"] = "refit" if kept else "fit"
    print(f"scan: the fit from {name} = {vals[j, k]:.5g} ends at loss {res.loss:.4e} "
          f"({'below' if kept else 'not below'} the fit's {best.loss:.4e}; "
          f"{'the refit' if kept else 'the fit'} kept)")
    return fits._replace(best=res if kept else best, start=zs[j] if kept else fits.start,
                         values=values, losses=losses, scan=rec)


def note(rec: dict[str, Any]) -> str:
    """The report's line on a scan record of `rescue`."""
    lo, hi = rec["values"][0], rec["values"][-1]
    head = (f"scan: the fit fell short of the stated noise; {len(rec['losses'])} runs along "
            f"{rec['name']} ({lo:.4g} .. {hi:.4g}, the others held)")
    if rec["refit"] is None:
        return head + " found no lower point: the fit is kept"
    r = rec["refit"]
    return (head + f" found a lower point at {r['start'][rec['name']]:.4g}; the fit from it "
            f"ended at loss {r['loss']:.4e} ({r['status']}), "
            + ("reported here" if rec["kept"] == "refit" else
               "not below the first fit's, which is reported"))
