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

__all__ = ["SearchResult", "cma_search", "default_population", "default_workers", "run_all",
           "evaluate"]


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
               workers: int = 1, objective: str = "loss") -> SearchResult:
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
    """
    import cmaes

    if generations < 0:
        raise ValueError(f"generations = {generations} is out of range: allowed >= 0")
    if not sigma > 0:
        raise ValueError(f"sigma = {sigma} is out of range: allowed > 0")
    z0 = np.asarray(z0, np.float64)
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
    else:
        first, resumed = float(loss(z0)), False
        st = {"es": cmaes.CMA(mean=z0.copy(), sigma=sigma, population_size=pop, seed=seed),
              "best_z": z0, "best_loss": first if math.isfinite(first) else math.inf,
              "evaluations": 1, "generation": 0, "objective": objective,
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
        zs = [np.asarray(es.ask(), np.float64) for _ in range(es.population_size)]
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
        sols = list(zip(zs, _ranked(values), strict=True))
        es.tell(sols)
        st["generation"] += 1
        h = st["history"]
        h["best_loss"].append(st["best_loss"])
        h["median_loss"].append(float(np.median([v for _, v in sols])))
        h["spread"].append(float(np.sqrt(np.mean(np.var(np.stack(zs), axis=0)))))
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
                        np.array(es.mean, np.float64))
