"""Where the fits of `rocksph calibrate` start: the screening, the CMA-ES search
(`calibration.search`) and the restarts (`--multi-start`); the fit loop is `calibration.fit`.

* no search: the best of `--screen` random starts, then one fit (`--multi-start K`: fits
  from it and K - 1 random perturbations of it, in order);
* `--search G`: G generations of CMA-ES from the start (`--search-dtype float32`: its runs in
  float32), one fit from the search's best point;
  `--multi-start K` restarts the whole stage up to K times, each search with the next seed
  and twice the population (IPOP-CMA-ES), so that a restart explores more broadly.

With `stop` (the stated noise's restart rule, `calibration.misfit.agree`: two fits that
pass the misfit test with chi^2 within 9 of each other), the restarts end as soon as it holds.
Measured on the tiny twin (docs/calibration.md): fits from the K best screened starts recover
fewer starts than perturbations of the best.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

__all__ = ["Fits", "run_fits", "workers"]


class Fits(NamedTuple):
    """What `run_fits` did: the best FitResult by loss, every fit, the best fit's start
    (latent), its search record (or None), and every point evaluated by the searches and
    the fits: values (E, P) in user units, losses (E,) (for `report.other_minima`); `scan`:
    the record of `calibration.scan.rescue` where it ran after them."""

    best: Any
    results: list
    start: np.ndarray
    search: dict | None
    values: np.ndarray
    losses: np.ndarray
    scan: dict | None = None  # calibration/scan.py's record, where it ran


def _fits(problem, best, results, start, search, records) -> Fits:
    vals = [np.asarray(r.history["values"], np.float64).reshape(-1, len(problem.names))
            for r in results]
    losses = [np.asarray(r.history["loss"], np.float64) for r in results]
    for rec in records:  # a mean-curve search's losses are not the fit's: kept apart
        if rec is not None and not rec.get("realizations"):
            vals.append(np.stack([problem.values(z) for z in rec["points"]]))
            losses.append(np.asarray(rec["losses"], np.float64))
    return Fits(best, results, start, search, np.concatenate(vals), np.concatenate(losses))


def _search(args, problem, z0, out: Path, k: int) -> tuple[np.ndarray, dict]:
    """Restart k of the CMA-ES stage from z0: (best point, search record with values)."""
    from calibration import search

    names = problem.names
    pop = (args.search_population or search.default_population(len(names))) * 2 ** k

    def progress(g: int, info: dict) -> None:
        vals = ", ".join(f"{n}={v:.5g}" for n, v in zip(names, problem.values(info["z"]),
                                                         strict=True))
        print(f"  search generation {g}: best loss {info['loss']:.4e} (median "
              f"{info['median_loss']:.4e}, spread {info['spread']:.3f})  {vals}", flush=True)

    n_workers = workers(args)
    k_real = args.search_realizations
    what = _objective(k_real)
    kw = dict(sigma=args.spread, population=pop, seed=args.seed + k,
              state_file=out / _suffix("search_state.pkl", k), resume=args.resume,
              callback=progress, workers=n_workers, objective=what)
    stages = (search.default_stages(names, args.search) if args.search_stages == "auto"
              else None)
    if stages is None:
        res = search.cma_search(_search_loss(problem, k_real, args.seed), z0,
                                generations=args.search, **kw)
    else:
        print("search in stages: " + "; ".join(
            f"{s.generations} generations" + (f" with {', '.join(s.held)} held" if s.held
                                              else f" on all at {s.sigma_fraction:.2g} x the step")
            for s in stages))
        res = search.staged_search(_search_loss(problem, k_real, args.seed), z0, names,
                                   stages, **kw)
    dtype = str(np.dtype(problem.dtype))
    runs = res.evaluations * max(k_real, 1) * len(problem.problems)
    print(f"search {k}: {res.message} after {res.generations} generations of {pop}, "
          f"{runs} {dtype} runs ({n_workers} at once): {what} "
          f"{res.history['best_loss'][0]:.4e} -> {res.loss:.4e}; fitting from its best point")
    values = dict(zip(names, problem.values(res.z).tolist(), strict=True))
    mean = dict(zip(names, problem.values(res.mean).tolist(), strict=True))
    staged = None if stages is None else [dataclasses.asdict(s) for s in stages]
    return res.z, {**res.as_dict(), "population": pop, "values": values, "mean_values": mean,
                   "stages": staged,
                   "dtype": dtype, "workers": n_workers, "realizations": k_real, "runs": runs}


def _objective(realizations: int) -> str:
    return (f"the loss of the mean curve over {realizations} realizations" if realizations
            else "loss")


def _search_loss(problem, realizations: int, seed: int) -> Callable[[np.ndarray], float]:
    """The search's objective: the fit's loss from one run, or with `realizations` K >= 2
    the loss of the mean curve over K runs around each point (`realization.mean_loss`)."""
    if not realizations:
        return lambda z: _loss(problem, z)
    from calibration import realization

    return lambda z: realization.mean_loss(problem, z, realizations, seed=seed)


def workers(args) -> int:
    """Forward runs at once: `--workers`, else `search.default_workers()`."""
    from calibration import search

    return args.workers or search.default_workers()


def _loss(problem, z) -> float:
    """The fit's loss at latent z from one forward run (sum of squared residuals)."""
    return float(np.sum(problem.residuals(z) ** 2))


def _suffix(name: str, k: int) -> str:
    return name if k == 0 else f"{name}.start{k}"


def _screened(args, problem, z0) -> np.ndarray:
    from calibration import fit, search

    cands = fit.random_starts(z0, args.screen, args.spread, args.seed + 1000)
    losses = search.evaluate(lambda c: _loss(problem, c), cands, workers(args),
                             first_alone=True)  # the screen's first run compiles the fit's curves
    print("screened starts: loss " + ", ".join(f"{v:.4g}" for v in losses)
          + f"; fitting from start {int(np.argmin(losses))}")
    return cands[int(np.argmin(losses))]


def run_fits(args, problem, z0, out: Path, fit_kwargs: dict[str, Any],
             stop: Callable[[list], bool] | None = None, search_problem=None) -> Fits:
    """The fits of the module docstring from latent z0; the searches evaluate
    `search_problem` (default `problem`: the same curves, possibly in lower precision)."""
    from calibration import fit

    if args.search > 0:
        results, starts, searches = [], [], []
        for k in range(args.multi_start):
            state = out / _suffix("fit_state.json", k)
            if args.resume and state.exists() and not (
                    out / _suffix("search_state.pkl", k)).exists():
                zk, rec = z0, None  # the fit resumes from its own state
            else:  # a finished search is read back (no new runs), a stopped one continues
                zk, rec = _search(args, problem if search_problem is None else search_problem,
                                   z0, out, k)
            results.append(fit.fit(problem, zk, state_file=state, **fit_kwargs))
            starts.append(zk)
            searches.append(rec)
            if stop is not None and stop(results):
                break
        _report_unused(len(results), args.multi_start)
        i = min(range(len(results)), key=lambda j: results[j].loss)
        return _fits(problem, results[i], results, starts[i], searches[i], searches)
    if args.screen > 1 and not (args.resume and (out / "fit_state.json").exists()):
        z0 = _screened(args, problem, z0)
    if args.multi_start == 1:
        best = fit.fit(problem, z0, state_file=out / "fit_state.json", **fit_kwargs)
        return _fits(problem, best, [best], z0, None, [])
    starts = fit.random_starts(z0, args.multi_start, args.spread, args.seed)
    best, results = fit.multi_start(problem, starts, state_file=out / "fit_state.json",
                                    stop=stop, **fit_kwargs)
    _report_unused(len(results), len(starts))
    return _fits(problem, best, results, z0, None, [])


def _report_unused(done: int, planned: int) -> None:
    if done < planned:
        print(f"multi-start: fit {done} confirms the best fit (both reach the stated noise, "
              f"chi^2 within 9); {planned - done} start(s) not needed")
