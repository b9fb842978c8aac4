"""Fit loops on a `Problem`: Optax (Adam, L-BFGS) and Levenberg-Marquardt, multi-start, and a
JSON state file for checkpoint / resume.

`fit(..., method='adam')` is an Optax loop (`opt.init` / `opt.update` / `optax.apply_updates`,
Adam by default, in latent units); `method='lm'` is Levenberg-Marquardt on the residual Jacobian
(forward mode recommended); `method='lbfgs'` takes the `optax.lbfgs` direction with a host-side
Armijo backtracking line search (forward runs). All write a JSON state file atomically after
every iteration; `resume=True` continues from it and gives the same iterates as an
uninterrupted run.
`multi_start` runs several starts. The problem classes and the differentiable curve live in
`calibration.problem` and are re-exported here; the analysis (sensitivity, correlation,
Laplace) is `calibration.analysis`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
import optax

from calibration.problem import (
    JointProblem,
    Mode,
    Problem,
    curve_jacobian,
    raw_specs,
    sampled_curve,
)
from rocksph_jax.io import atomic_path

__all__ = ["Problem", "JointProblem", "Mode", "FitResult", "raw_specs", "sampled_curve",
           "curve_jacobian", "fit", "multi_start", "random_starts", "STATE_VERSION"]

STATE_VERSION = 1


# ---- fit loops ---------------------------------------------------------------------------------
@dataclasses.dataclass
class FitResult:
    """Outcome of one fit: best latent z and user values, history of every evaluated point."""

    names: list[str]
    z: np.ndarray
    values: np.ndarray
    loss: float
    converged: bool
    iterations: int
    history: dict[str, list]
    message: str = ""

    @property
    def status(self) -> str:
        """'converged', 'stalled' (no step decreased the loss: not a convergence test),
        'iteration limit' or 'failed' (a non-finite loss or gradient)."""
        if self.converged:
            return "converged"
        if self.message.startswith("stalled"):
            return "stalled"
        return "iteration limit" if self.message == "iteration limit" else "failed"

    def as_dict(self) -> dict[str, Any]:
        return {"names": self.names, "z": self.z.tolist(), "values": self.values.tolist(),
                "loss": self.loss, "converged": self.converged, "status": self.status,
                "iterations": self.iterations, "history": self.history,
                "message": self.message}


def _write_state(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(payload, indent=1))


def _read_state(path, method: str, names: list[str]) -> dict[str, Any]:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: fit state is not valid JSON ({err}); delete it to start "
                         "afresh") from None
    if data.get("version") != STATE_VERSION:
        raise ValueError(f"{path}: fit state version {data.get('version')!r}; expected "
                         f"{STATE_VERSION}")
    if data.get("method") != method or data.get("names") != names:
        raise ValueError(f"{path}: fit state is for method {data.get('method')!r} and parameters "
                         f"{data.get('names')}; this fit is {method!r} with {names}")
    return data


def _leaves_to_json(tree) -> list:
    return [{"dtype": str(np.asarray(x).dtype), "value": np.asarray(x).tolist()}
            for x in jax.tree_util.tree_leaves(tree)]


def _leaves_from_json(template, leaves: list):
    treedef = jax.tree_util.tree_structure(template)
    return jax.tree_util.tree_unflatten(
        treedef, [jnp.asarray(np.asarray(v["value"], dtype=v["dtype"])) for v in leaves])


class _Loop:
    """Mutable loop state shared by the Adam and LM loops (saved to / restored from JSON)."""

    def __init__(self, problem: Problem, method: str, z0, lam: float, state_file,
                 callback) -> None:
        self.problem, self.method, self.state_file, self.callback = (problem, method,
                                                                     state_file, callback)
        self.z = np.asarray(z0, np.float64)
        self.it, self.lam, self.small = 0, float(lam), 0
        self.converged, self.message, self.opt_state = False, "", None
        self.hist: dict[str, list] = {"loss": [], "values": [], "z": [], "grad_norm": [],
                                      "lm_lambda": []}

    def restore(self, data: dict[str, Any]) -> None:
        self.z, self.it, self.lam = np.asarray(data["z"], np.float64), data["iteration"], \
            data["lm_lambda"]
        self.small, self.hist = data["small_steps"], data["history"]
        self.converged, self.message = data["converged"], data["message"]
        if self.opt_state is not None:
            self.opt_state = _leaves_from_json(self.opt_state, data["opt_state"])

    def save(self, done: bool = False) -> None:
        if self.state_file is None:
            return
        _write_state(self.state_file, {
            "version": STATE_VERSION, "method": self.method, "names": self.problem.names,
            "iteration": self.it, "z": self.z.tolist(), "lm_lambda": self.lam,
            "small_steps": self.small, "history": self.hist, "done": done,
            "opt_state": None if self.opt_state is None else _leaves_to_json(self.opt_state),
            "converged": self.converged, "message": self.message})

    def record(self, loss_val: float, g: np.ndarray) -> None:
        h = self.hist
        h["loss"].append(float(loss_val))
        h["z"].append(self.z.tolist())
        h["values"].append(self.problem.values(self.z).tolist())
        h["grad_norm"].append(float(np.linalg.norm(g)))
        h["lm_lambda"].append(self.lam if self.method == "lm" else None)
        if self.callback is not None:
            self.callback(self.it, {"loss": float(loss_val), "values": h["values"][-1]})

    def result(self) -> FitResult:
        h = self.hist
        if not h["loss"]:
            raise ValueError("fit: no point was evaluated (non-finite loss at the start?)")
        best = int(np.argmin(h["loss"]))
        return FitResult(self.problem.names, np.asarray(h["z"][best]),
                         np.asarray(h["values"][best]), h["loss"][best], self.converged,
                         self.it, h, self.message)


def fit(problem: Problem, z0: np.ndarray, *, method: Literal["adam", "lm", "lbfgs"] = "adam",
        iterations: int = 50, optimizer: optax.GradientTransformation | None = None,
        learning_rate: float = 0.05, lm_lambda: float = 1e-2, ftol: float = 1e-6,
        xtol: float = 1e-6, atol: float = 1e-12, patience: int = 3, max_step: float = 1.0,
        state_file: str | os.PathLike | None = None, resume: bool = False,
        callback: Callable[[int, dict[str, Any]], None] | None = None) -> FitResult:
    """Minimise `problem`'s loss from latent `z0` with at most `iterations` updates.

    Adam (`optimizer`, default `optax.adam(learning_rate)`, in latent units) or
    Levenberg-Marquardt (`lm_lambda` initial damping, Marquardt diagonal scaling, needs the
    residual Jacobian: forward mode recommended). Converged: loss <= atol, or a relative loss
    decrease < ftol `patience` times in a row (Adam) / on an accepted step (LM), an LM step
    with max |dz| < xtol, or (LM) residuals orthogonal to the Jacobian to 1e-4 (MINPACK's
    gtol). An LM fit that no damped step improves is 'stalled' (`FitResult.status`), not
    converged. `max_step` caps an LM step (latent units). The state file (JSON,
    written atomically after every iteration) lets `resume=True` continue identically (also a
    finished run stopped by the iteration limit, given more `iterations`). Returns the best
    evaluated point.
    """
    if method not in ("adam", "lm", "lbfgs"):
        raise ValueError(f"method = {method!r} is out of range: allowed 'adam', 'lm' or "
                         "'lbfgs'")
    if iterations < 0:
        raise ValueError(f"iterations = {iterations} is out of range: allowed >= 0")
    loop = _Loop(problem, method, z0, lm_lambda, state_file, callback)
    opt = optimizer or (optax.adam(learning_rate) if method == "adam"
                        else optax.lbfgs(learning_rate=None, linesearch=None))
    dtype = problem.dtype
    if method in ("adam", "lbfgs"):
        loop.opt_state = opt.init(jnp.asarray(loop.z, dtype))
    if resume and state_file is not None and os.path.exists(state_file):
        data = _read_state(state_file, method, problem.names)
        loop.restore(data)
        more = data.get("message") == "iteration limit" and iterations > loop.it
        if data.get("done") and not more:
            return loop.result()
        if data.get("done") and method != "lm":  # extend a finished run: its last point is
            for v in loop.hist.values():  # evaluated again (same numbers) and updated from
                v.pop()
            loop.small = max(loop.small - 1, 0)
    if method == "adam":
        _adam(loop, opt, iterations, ftol, atol, patience, dtype)
    elif method == "lbfgs":
        _lbfgs(loop, opt, iterations, ftol, atol, patience, dtype, max_step)
    else:
        _lm(loop, iterations, ftol, xtol, atol, max_step)
    loop.save(done=True)
    return loop.result()


def _gradient_or_stop(loop: _Loop, iterations: int, ftol: float, atol: float,
                      patience: int) -> np.ndarray | None:
    """One loss-and-gradient evaluation of a first-order loop, recorded; None (with
    `loop.message`, and `loop.converged` where it is) when the loop must stop: a non-finite
    value, loss <= atol, `patience` relative decreases below ftol, or the iteration limit."""
    loss_val, g, _ = loop.problem.loss_and_grad(loop.z)
    if not (math.isfinite(loss_val) and np.all(np.isfinite(g))):
        loop.message = f"non-finite loss or gradient at iteration {loop.it}"
        return None
    loop.record(loss_val, g)
    h = loop.hist["loss"]
    if len(h) > 1:
        loop.small = loop.small + 1 if abs(h[-2] - h[-1]) <= ftol * max(h[-2], 1e-300) else 0
    if loss_val <= atol or loop.small >= patience:
        loop.converged, loop.message = True, "loss <= atol" if loss_val <= atol else "ftol"
        return None
    if loop.it >= iterations:
        loop.message = "iteration limit"
        return None
    return g


def _adam(loop: _Loop, opt, iterations: int, ftol: float, atol: float, patience: int,
          dtype) -> None:
    while True:
        g = _gradient_or_stop(loop, iterations, ftol, atol, patience)
        if g is None:
            return
        zj = jnp.asarray(loop.z, dtype)
        updates, loop.opt_state = opt.update(jnp.asarray(g, dtype), loop.opt_state, zj)
        loop.z = np.asarray(optax.apply_updates(zj, updates), np.float64)
        loop.it += 1
        loop.save()


def _lbfgs(loop: _Loop, opt, iterations: int, ftol: float, atol: float, patience: int,
           dtype, max_step: float, c1: float = 1e-4, max_backtracks: int = 8) -> None:
    """optax.lbfgs (two-loop recursion, memory 10) for the direction, a host-side Armijo
    backtracking line search (step halved up to `max_backtracks` times, forward runs only)
    for its length; max |dz| of a step capped at `max_step`."""
    while True:
        g = _gradient_or_stop(loop, iterations, ftol, atol, patience)
        if g is None:
            return
        zj = jnp.asarray(loop.z, dtype)
        step, state = opt.update(jnp.asarray(g, dtype), loop.opt_state, zj)
        step = np.asarray(step, np.float64)
        big = float(np.max(np.abs(step)))
        if big > max_step:
            step = step * (max_step / big)
        slope, t = float(g @ step), 1.0
        if not slope < 0:  # not a descent direction: a gradient step of the same length
            step, slope = -g * (np.linalg.norm(step) / max(np.linalg.norm(g), 1e-300)), 0.0
            slope = float(g @ step)
        for _ in range(max_backtracks):
            new = float(np.sum(loop.problem.residuals(loop.z + t * step) ** 2))
            if math.isfinite(new) and new <= loop.hist["loss"][-1] + c1 * t * slope:
                break
            t *= 0.5
        else:
            loop.message = f"stalled: no decrease after {max_backtracks} step halvings"
            return
        loop.opt_state = state
        loop.z = loop.z + t * step
        loop.it += 1
        loop.save()


def _cosine(J: np.ndarray, r: np.ndarray) -> float:
    """MINPACK's gtol measure: max_i |J_i . r| / (|J_i| |r|), 0 at a stationary point."""
    den = np.linalg.norm(J, axis=0) * max(float(np.linalg.norm(r)), 1e-300)
    return float(np.max(np.abs(J.T @ r) / np.where(den > 0, den, 1.0)))


def _lm(loop: _Loop, iterations: int, ftol: float, xtol: float, atol: float,
        max_step: float, gtol: float = 1e-4, max_trials: int = 8,
        gn_lambda: float = 1.0) -> None:
    """Levenberg-Marquardt: (J^T J + lam diag(J^T J)) dz = -J^T r, max |dz| capped at
    `max_step` latent units (a trust region); lam / 3 on success, * 4 on failure. When no
    damped step helps the fit is 'stalled' (not converged) unless that step was < xtol;
    converged also when the residual is orthogonal to the Jacobian columns to `gtol`. ftol /
    xtol count as convergence only at damping <= `gn_lambda` (near the Gauss-Newton step):
    a tiny step under heavy damping is reported 'stalled'."""
    r, J, _, _ = loop.problem.outputs_jacobian(loop.z)
    while True:
        loss_val = float(r @ r)
        if not math.isfinite(loss_val):
            loop.message = f"non-finite loss at iteration {loop.it}"
            return
        if not loop.hist["loss"] or loop.hist["z"][-1] != loop.z.tolist():
            loop.record(loss_val, 2.0 * J.T @ r)
        if loss_val <= atol:
            loop.converged, loop.message = True, "loss <= atol"
            return
        if loop.it >= iterations:
            loop.message = "iteration limit"
            return
        A, g = J.T @ J, J.T @ r
        if _cosine(J, r) < gtol:
            loop.converged, loop.message = True, "gtol"
            return
        d = np.maximum(np.diag(A), 1e-12 * max(np.max(np.diag(A)), 1e-300))
        accepted = False
        for _ in range(max_trials):
            dz = np.linalg.solve(A + loop.lam * np.diag(d), -g)
            big = float(np.max(np.abs(dz)))
            if big > max_step:
                dz = dz * (max_step / big)
            z_new = loop.z + dz
            # a trial needs the residuals only (one forward run); the Jacobian (~4-6 runs) is
            # computed for the accepted step
            new = float(np.sum(loop.problem.residuals(z_new) ** 2))
            if math.isfinite(new) and new < loss_val:
                accepted, trial_lam = True, loop.lam
                break
            loop.lam *= 4.0
        if not accepted:
            # no damped step decreases the loss: converged only if the last step was already
            # below xtol; otherwise the fit stalled (a kink of the model's roughness, a valley
            # floor or a bound), which is not a convergence test and is reported as such
            loop.converged = float(np.max(np.abs(dz))) < xtol and loop.lam <= gn_lambda
            loop.message = ("xtol" if loop.converged else
                            f"stalled: no decrease after {max_trials} damping increases "
                            f"(gradient cosine {_cosine(J, r):.2g} > gtol {gtol:g})")
            return
        r, J, _, _ = loop.problem.outputs_jacobian(z_new)
        new = float(r @ r)  # the same run as the trial's, with its derivatives
        loop.z = z_new
        loop.lam = max(loop.lam / 3.0, 1e-9)
        loop.it += 1
        if (loss_val - new) <= ftol * loss_val or float(np.max(np.abs(dz))) < xtol:
            loop.record(new, 2.0 * J.T @ r)
            test = "ftol" if (loss_val - new) <= ftol * loss_val else "xtol"
            # a tiny step under heavy damping is a gradient crawl, not a Gauss-Newton minimum
            loop.converged = trial_lam <= gn_lambda
            loop.message = test if loop.converged else (
                f"stalled: {test} met only at damping {trial_lam:.3g} > {gn_lambda:g}")
            return
        loop.save()


def random_starts(z0: np.ndarray, n: int, spread: float = 0.3, seed: int = 0) -> list[np.ndarray]:
    """`z0` and n - 1 latent starts z0 + spread N(0, 1) (seeded, reproducible)."""
    rng = np.random.default_rng(seed)
    z0 = np.asarray(z0, np.float64)
    return [z0] + [z0 + spread * rng.standard_normal(z0.shape) for _ in range(max(n, 1) - 1)]


def multi_start(problem: Problem, starts: Sequence[np.ndarray], *,
                state_file: str | os.PathLike | None = None,
                stop: Callable[[list[FitResult]], bool] | None = None, **fit_kwargs
                ) -> tuple[FitResult, list[FitResult]]:
    """Fit from the starts in order (state files `<state_file>.startN` when given); best by
    loss. With `stop`, called with the fits so far after each one, True ends the restarts (the
    remaining starts are not fitted)."""
    results: list[FitResult] = []
    for i, z0 in enumerate(starts):
        sf = None if state_file is None else f"{state_file}.start{i}"
        results.append(fit(problem, z0, state_file=sf, **fit_kwargs))
        if stop is not None and stop(results):
            break
    return min(results, key=lambda r: r.loss), results
