"""A global first stage for a fit: CMA-ES over the latent coordinate, derivative-free.

Past a curve's main drop the loss of a flawed specimen is a sequence of crack events: along
every segment measured on the twins it has several local minima, and the truth sits in a
pit a few per cent wide (docs/calibration.md). A local method (Levenberg-Marquardt) from a
start 20-30 % off ends in whichever minimum is nearest. CMA-ES (the evolution strategy of
Hansen & Ostermeier, here the `cmaes` library) samples a population around a mean, moves the
mean to the better half and adapts the sampling covariance: a population of a few spread
runs sees the loss on the scale of its spread, not the crack events between neighbouring
points, and the covariance follows the correlated valleys (cohesion against softening
threshold, log10 k against m). Only forward runs are needed (no tangents), and each
generation's state is saved, so that a stopped search continues where it was. A generation's
samples are independent runs: `workers` of them run at once on threads (XLA releases the GIL;
on 2 CPU cores one run uses little of the second core, so two at once nearly double the
throughput, docs/performance.md), with the same samples and ranking as one after another.

`cma_search(loss, z0, ...)` returns the best point evaluated; the fit then starts there.
`staged_search` runs it in stages that hold some parameters at the previous stage's mean
(`default_stages`: for a fit of cohesion, softening threshold and the tensile pair, the
softening threshold first held, then the tensile parameters, then none).
"""

from __future__ import annotations

import dataclasses
import math
import os
import pickle
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

__all__ = ["SearchResult", "Stage", "cma_search", "default_population", "default_stages",
           "default_workers", "run_all", "evaluate", "staged_search"]


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """Outcome of a search: best latent point `z` (P,) and its `loss`, evaluation count,
    generations run, why it ended (`message`), per generation the best loss so far, the
    generation's median loss and the RMS latent spread of its samples; every evaluated
    point (`points` (E, P) latent, `losses` (E,)): where else the loss is low; and `mean`
    (P,), the centre of the final sampling distribution (CMA-ES's estimate of the minimiser,
    a weighted mean of each generation's better samples).

    On a noisy loss the two differ: `z` is the lowest of hundreds of noisy values, so it is
    drawn towards points whose one run happened to fit well (past a flawed specimen's peak, a
    lucky crack sequence); `mean` averages over the samples. Which lands nearer the truth was
    measured on the ~800-particle twin (docs/calibration.md): neither consistently; the fit
    starts from `z`, and fit.json records both."""

    z: np.ndarray
    loss: float
    evaluations: int
    generations: int
    message: str
    history: dict[str, list[float]]
    points: np.ndarray
    losses: np.ndarray
    mean: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        return {"z": self.z.tolist(), "loss": self.loss, "evaluations": self.evaluations,
                "generations": self.generations, "message": self.message,
                "history": self.history, "points": self.points.tolist(),
                "losses": self.losses.tolist(), "mean": self.mean.tolist()}


def default_population(n_params: int) -> int:
    """CMA-ES's default population 4 + floor(3 ln P) (8 for 4 parameters)."""
    return 4 + int(3 * math.log(n_params))


def default_workers() -> int:
    """Runs at once by default: the CPU cores this process may use on the CPU backend (each
    XLA:CPU run of a calibration scene keeps about one core busy), 1 on an accelerator."""
    import jax

    if jax.default_backend() != "cpu":
        return 1
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_all(fn: Callable[[np.ndarray], Any], zs: Sequence[np.ndarray],
            workers: int = 1, first_alone: bool = False) -> list[Any]:
    """`[fn(z) for z in zs]`, `workers` at a time on threads (same values, same order; `fn`
    must be safe to call from threads, as a jitted JAX function is). `first_alone`: where
    `fn`'s programs may not be compiled yet, `fn(zs[0])` runs first on the calling thread,
    so that they compile once, there, and the threads only execute them (otherwise every
    thread compiles the same program at once: a core's time lost, and XLA's compiler run
    concurrently on threads with their own stacks)."""
    if workers < 1:
        raise ValueError(f"workers = {workers} is out of range: allowed >= 1")
    if workers == 1 or len(zs) < 2:
        return [fn(z) for z in zs]
    head = [fn(zs[0])] if first_alone else []
    rest = zs[len(head):]
    if len(rest) < 2:
        return head + [fn(z) for z in rest]
    with ThreadPoolExecutor(max_workers=min(workers, len(rest))) as pool:
        return head + list(pool.map(fn, rest))


def evaluate(loss: Callable[[np.ndarray], float], zs: Sequence[np.ndarray],
             workers: int = 1, first_alone: bool = False) -> list[float]:
    """`[float(loss(z)) for z in zs]`, `workers` at a time on threads (`run_all`)."""
    return [float(v) for v in run_all(loss, zs, workers, first_alone)]


def _ranked(values: list[float]) -> list[float]:
    """The generation's losses with each non-finite one put behind every finite one (CMA-ES
    needs an ordering)."""
    finite = [v for v in values if math.isfinite(v)]
    behind = 10.0 * max(max(finite, default=1.0), 1.0)
    return [v if math.isfinite(v) else behind for v in values]


def _save(path, payload: dict[str, Any]) -> None:
    tmp = f"{path}.tmp"
    with open(tmp, "wb") as fh:
        pickle.dump(payload, fh)
    os.replace(tmp, path)


def cma_search(loss: Callable[[np.ndarray], float], z0: np.ndarray, *, sigma: float = 0.3,
               generations: int = 20, population: int | None = None, seed: int = 0,
               state_file: str | os.PathLike | None = None, resume: bool = False,
               callback: Callable[[int, dict[str, Any]], None] | None = None,
               workers: int = 1, objective: str = "loss",
               free: Sequence[int] | None = None) -> SearchResult:
    """Minimise `loss(z)` (z (P,) latent, one forward run per call) by CMA-ES from mean `z0`.

    `sigma`: initial sampling step in latent units (0.3 ~ 30 % of a log-scaled parameter, the
    size of the start errors it is meant to remove); `generations` x `population` (default
    `default_population(P)`) runs at most, fewer when the library's stopping tests (flat
    losses or a collapsed step) end it first. The start itself is evaluated first and counts
    as a candidate. `state_file` (pickle, written atomically after every generation) with
    `resume=True` continues a stopped search with the same samples (up to the round-off of
    the saved covariance). `callback(g, info)` runs after each generation g with the best
    loss and point so far and the generation's median loss and sample spread. A non-finite
    loss is ranked behind every finite one (and never becomes the best point). `workers`:
    a generation's samples evaluated that many at a time (`evaluate`; the result does not
    depend on it). `objective`: a name for what `loss` computes, saved with the state; a
    resumed search whose saved name differs is refused (its losses would not compare).
    `free`: the indices of z searched (default all); the others stay at z0's values in every
    sample (a stage of `staged_search`). Points, `z` and `mean` are full (P,) vectors.
    """
    import cmaes

    if generations < 0:
        raise ValueError(f"generations = {generations} is out of range: allowed >= 0")
    if not sigma > 0:
        raise ValueError(f"sigma = {sigma} is out of range: allowed > 0")
    z0 = np.asarray(z0, np.float64)
    idx = np.arange(z0.size) if free is None else np.asarray(free, int)
    if idx.size == 0 or len(set(idx.tolist())) != idx.size or not (
            (idx >= 0) & (idx < z0.size)).all():
        raise ValueError(f"free = {idx.tolist()} is out of range: allowed distinct indices in "
                         f"[0, {z0.size})")

    def full(zf) -> np.ndarray:
        z = z0.copy()
        z[idx] = zf
        return z

    pop = population or default_population(z0.size)
    if pop < 2:
        raise ValueError(f"population = {pop} is out of range: allowed >= 2")
    if workers < 1:
        raise ValueError(f"workers = {workers} is out of range: allowed >= 1")
    if resume and state_file is not None and os.path.exists(state_file):
        with open(state_file, "rb") as fh:
            st = pickle.load(fh)
        resumed = True
        saved = st.get("objective", "loss")
        if saved != objective:
            raise ValueError(f"--resume: the saved search ({state_file}) minimised {saved}, "
                             f"this one {objective}: allowed only with the same objective")
        if st.get("free", list(range(z0.size))) != idx.tolist():
            raise ValueError(f"--resume: the saved search ({state_file}) searched coordinates "
                             f"{st.get('free')}, this one {idx.tolist()}: allowed only the same")
    else:
        first, resumed = float(loss(z0)), False
        st = {"es": cmaes.CMA(mean=z0[idx].copy(), sigma=sigma, population_size=pop, seed=seed),
              "best_z": z0, "best_loss": first if math.isfinite(first) else math.inf,
              "evaluations": 1, "generation": 0, "objective": objective,
              "free": idx.tolist(),
              "points": [z0], "losses": [first],
              "message": "generation limit",
              "history": {"best_loss": [first], "median_loss": [first], "spread": [sigma]}}
    es = st["es"]
    while st["generation"] < generations:
        if es.should_stop():
            st["message"] = "converged: the population's losses or steps collapsed"
            break
        # the library's pickle does not keep its random state: a seed per generation makes a
        # resumed search draw the samples the uninterrupted one would
        es.reseed_rng(seed * 1_000_003 + st["generation"])
        zfs = [np.asarray(es.ask(), np.float64) for _ in range(es.population_size)]
        zs = [full(zf) for zf in zfs]
        # a fresh search compiled its programs on the start's run; a resumed one compiles
        # them on its first generation's first sample
        values = evaluate(loss, zs, workers, first_alone=resumed)
        resumed = False
        for z, value in zip(zs, values, strict=True):
            st["evaluations"] += 1
            st["points"].append(z)
            st["losses"].append(value)
            if value < st["best_loss"]:  # False for NaN
                st["best_loss"], st["best_z"] = value, z
        sols = list(zip(zfs, _ranked(values), strict=True))
        es.tell(sols)
        st["generation"] += 1
        h = st["history"]
        h["best_loss"].append(st["best_loss"])
        h["median_loss"].append(float(np.median([v for _, v in sols])))
        h["spread"].append(float(np.sqrt(np.mean(np.var(np.stack(zfs), axis=0)))))
        if state_file is not None:
            _save(state_file, st)
        if callback is not None:
            callback(st["generation"], {"loss": st["best_loss"], "z": st["best_z"],
                                        "median_loss": h["median_loss"][-1],
                                        "spread": h["spread"][-1]})
    return SearchResult(np.asarray(st["best_z"]), float(st["best_loss"]), st["evaluations"],
                        st["generation"], st["message"],
                        {k: list(v) for k, v in st["history"].items()},
                        np.stack(st["points"]), np.asarray(st["losses"], np.float64),
                        full(np.array(es.mean, np.float64)))


@dataclasses.dataclass(frozen=True)
class Stage:
    """One stage of `staged_search`: the parameter `names` held at the stage's start (the
    previous stage's final mean), its `generations`, and its initial step as a fraction of
    the search's `sigma`."""

    held: tuple[str, ...]
    generations: int
    sigma_fraction: float = 1.0


# the parameters of the two failure mechanisms (`transforms.PARAMETERS` names)
SOFTENING = ("softening_threshold",)
TENSILE = ("tensile_strength_MPa", "weibull_log10_k", "weibull_m")


def default_stages(names: Sequence[str], generations: int) -> tuple[Stage, ...] | None:
    """The search's stages for a fit of `names` with `generations` in all, or None (one
    stage). Where the fit has the softening threshold, a tensile parameter and a third
    parameter (cohesion): 2/7 of the generations with the softening threshold held at its
    start, 2/7 with the tensile parameters held (the shear pair searched), the rest on all at
    a third of the step. Why: from one curve of a flawed specimen the four trade off along a
    valley (cohesion against the softening threshold, with the tensile pair compensating),
    and a search on all four from a 20-30 % start is drawn into that valley's far ends while
    the tensile strength is still 25-40 % off. Measured on that twin: no better than one
    stage (docs/calibration.md, "A staged search"); `rocksph calibrate --search-stages auto`."""
    names = list(names)
    tensile = tuple(n for n in names if n in TENSILE)
    if not (set(SOFTENING) <= set(names) and tensile
            and len(names) > len(SOFTENING) + len(tensile)):
        return None
    first = round(generations * 2 / 7)
    if first < 1 or generations - 2 * first < 1:
        return None
    return (Stage(SOFTENING, first), Stage(tensile, first),
            Stage((), generations - 2 * first, 1 / 3))


def staged_search(loss: Callable[[np.ndarray], float], z0: np.ndarray, names: Sequence[str],
                  stages: Sequence[Stage], *, sigma: float = 0.3, seed: int = 0,
                  state_file: str | os.PathLike | None = None, resume: bool = False,
                  **kw: Any) -> SearchResult:
    """`cma_search` in stages: each stage from the previous stage's final mean (CMA-ES's
    estimate of the minimiser; the first from z0), with its `held` parameters fixed there,
    `sigma * sigma_fraction` and seed `seed + k`; `state_file` gets a suffix per stage (a
    finished stage is read back on --resume). `kw`: population, workers, callback (given the
    generation counted over all stages), objective. The result: the best point of all stages,
    every point and loss, the histories one after another (each stage's start included), the
    last stage's message and mean."""
    names = list(names)
    parts: list[SearchResult] = []
    start, done = np.asarray(z0, np.float64), 0
    user_cb = kw.pop("callback", None)
    for k, stage in enumerate(stages):
        unknown = set(stage.held) - set(names)
        if unknown:
            raise ValueError(f"stage {k}: held {sorted(unknown)} are not fitted: allowed "
                             f"{names}")
        free = [i for i, n in enumerate(names) if n not in stage.held]
        cb = None if user_cb is None else (
            lambda g, info, off=done: user_cb(off + g, info))
        f = None if state_file is None else f"{state_file}.stage{k}"
        res = cma_search(loss, start, sigma=sigma * stage.sigma_fraction,
                         generations=stage.generations, seed=seed + k, state_file=f,
                         resume=resume, callback=cb, free=free, **kw)
        parts.append(res)
        start, done = res.mean, done + res.generations
    best = min(parts, key=lambda r: r.loss)
    history = {key: [v for r in parts for v in r.history[key]] for key in parts[0].history}
    return SearchResult(best.z, best.loss, sum(r.evaluations for r in parts), done,
                        parts[-1].message, history,
                        np.concatenate([r.points for r in parts]),
                        np.concatenate([r.losses for r in parts]), parts[-1].mean)
