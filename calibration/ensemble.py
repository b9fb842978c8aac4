"""Calibration on a seed-ensemble mean (`rocksph calibrate CASE --curve C --ensemble N`).

For a heterogeneous rock (`material.heterogeneity = "weibull"`) one run is one draw of the
rock's flaws. The simulated curve of an ensemble fit is the mean over the rock seeds
s0 .. s0 + N - 1 (s0 = the case's `material.seed`): one compiled model, the N members differing
only in `State.flaw_log_draw` (N, n), mapped one after another on a CPU (`lax.map`: no batched
`lax.cond`) or vmapped on an accelerator (`batch='auto'`). Derivatives go through the same
`jacfwd` / checkpointed `jacrev` as a single-curve fit; the draws are reparameterised, so the
derivatives w.r.t. log10 k and m are those of the fixed rocks.

Noise model, per station i (stresses in Pa):

    sigma_i^2 = sigma_meas^2 + s_seed,i^2 / N  [+ s_seed,i^2 / M]

s_seed,i the seed-to-seed sample std (ddof 1) of the members' stress at station i, sigma_meas
the measurement noise (`--noise-mpa`), M (`--target-specimens`, optional) the number of
specimens the measured curve averages (a single lab specimen is itself one draw of the rock:
M = 1). s_seed is computed at the start point and held fixed during a fit (fixed weights: an
exact Jacobian and a loss that LM can compare); `--noise-refresh K` recomputes it at the fitted
point and refits from there, K times. The residuals are r_i = (mean_i - measured_i) / sigma_i
(a station where the seeds disagree weighs less), chi^2 = sum r_i^2 over the S stations, and the
report's covariance is max(1, chi^2 / (S - P)) (J^T J)^-1 (absolute sigma, inflated where the fit
is worse than the noise model). The scalar features of a single-curve fit (peak stress and
strain, modulus, post-peak features) have no noise model and are not used.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from calibration import problem as single
from rocksph_jax.sph.compile_options import jit
from rocksph_jax.sph.materials.flaws import flaw_log_draws

__all__ = ["EnsembleProblem", "noise_sigma", "member_draws", "ensemble_problem", "check_case",
           "resolve_batch", "DEFAULT_NOISE_FRACTION"]

# --noise-mpa default: this fraction of the measured peak stress (a digitised curve is rarely
# better than ~1 % of its peak)
DEFAULT_NOISE_FRACTION = 0.01
_STATIC = ("model", "n_steps", "fields", "checkpoint", "batch")


def noise_sigma(member_stress_pa: np.ndarray, sigma_meas_pa: float,
                target_specimens: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(s_seed (S,), sigma (S,)) in Pa from the members' station stress (N, S) Pa:
    s_seed the std over the members (ddof 1), sigma^2 = sigma_meas^2 + s_seed^2 / N
    (+ s_seed^2 / M for M = `target_specimens` > 0)."""
    y = np.asarray(member_stress_pa, np.float64)
    n = y.shape[0]
    if n < 2:
        raise ValueError(f"--ensemble = {n} is out of range: allowed an integer >= 2")
    s_seed = np.std(y, axis=0, ddof=1)
    var = sigma_meas_pa**2 + s_seed**2 / n
    if target_specimens > 0:
        var = var + s_seed**2 / target_specimens
    return s_seed, np.sqrt(var)


def member_draws(n_particles: int, seeds: Sequence[int]) -> np.ndarray:
    """ln E draws (N, n) of the seeds (`flaws.flaw_log_draws`, float64)."""
    return np.stack([flaw_log_draws(n_particles, int(s)) for s in seeds])


def check_case(case: dict[str, Any], n: int) -> None:
    """One line naming the field and allowed range when `--ensemble n` cannot apply."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise ValueError(f"--ensemble = {n!r} is out of range: allowed an integer >= 2")
    if case["material"]["heterogeneity"] != "weibull":
        raise ValueError(
            f"--ensemble {n} with material.heterogeneity = "
            f"{case['material']['heterogeneity']!r} (every seed gives the same run): allowed "
            "with heterogeneity 'weibull' (--set material.heterogeneity=\"weibull\")")


def resolve_batch(batch: str) -> str:
    """'auto' -> 'vmap' on an accelerator, 'map' (members one after another) on CPU."""
    if batch not in ("auto", "vmap", "map"):
        raise ValueError(f"ensemble batch = {batch!r} is out of range: allowed 'auto', 'vmap' "
                         "or 'map'")
    if batch == "auto":
        return "map" if jax.default_backend() == "cpu" else "vmap"
    return batch


# ---- traced functions (module level: one compile per shape and static configuration) ---------
def _members(z, sa, params, state, draws, idx, st, *, batch, **k):
    """Members' station stress (N, S), record strain (R + 1,) and stress (N, R + 1)."""
    def one(draw):
        y, e, s = single._run_curve(z, sa, params, state.replace(flaw_log_draw=draw), idx, st,
                                    **k)
        return y, e, s

    ys, es, ss = jax.vmap(one)(draws) if batch == "vmap" else jax.lax.map(one, draws)
    return ys, es[0], ss


def _outputs(z, sa, params, state, draws, idx, st, target, sigma, **k):
    """(residuals (S,), mean station stress (S,)) stacked (2 S,); aux: that vector and the
    members' station stress (N, S)."""
    ys = _members(z, sa, params, state, draws, idx, st, **k)[0]
    mean = jnp.mean(ys, axis=0)
    out = jnp.concatenate([(mean - target) / sigma, mean])
    return out, (out, ys)


def _loss(z, sa, params, state, draws, idx, st, target, sigma, **k):
    out, _ = _outputs(z, sa, params, state, draws, idx, st, target, sigma, **k)
    r = out[: target.shape[0]]
    return jnp.sum(r * r), (r, out[target.shape[0]:])


_eval = jit(_members, static_argnames=_STATIC)
_out_jac = {"forward": jit(jax.jacfwd(_outputs, has_aux=True), static_argnames=_STATIC),
            "reverse": jit(jax.jacrev(_outputs, has_aux=True), static_argnames=_STATIC)}
_loss_grad_rev = jit(jax.value_and_grad(_loss, has_aux=True), static_argnames=_STATIC)


@dataclasses.dataclass(frozen=True, eq=False)
class EnsembleProblem:
    """A `problem.Problem` (`base`: run, fit parameters, stations, measured target) whose
    simulated curve is the mean over the rock seeds `seeds`, with the per-station noise model
    `sigma_pa` (S,) (module doc). Same interface as `Problem` for the fit loops, the report,
    the analysis and the profile."""

    base: single.Problem
    seeds: tuple[int, ...]
    draws: np.ndarray  # (N, n) ln E of each member
    sigma_meas_pa: float
    target_specimens: int
    s_seed_pa: np.ndarray  # (S,) seed-to-seed std where the noise model was taken
    sigma_pa: np.ndarray  # (S,)
    noise_at: tuple[float, ...]  # user-unit parameter values where s_seed was computed
    batch: str = "map"

    names = property(lambda self: self.base.names)
    specs = property(lambda self: self.base.specs)
    dtype = property(lambda self: self.base.dtype)
    model = property(lambda self: self.base.model)
    params = property(lambda self: self.base.params)
    stations = property(lambda self: self.base.stations)
    target = property(lambda self: self.base.target)
    weights = property(lambda self: self.base.weights)
    mode = property(lambda self: self.base.mode)
    n_steps = property(lambda self: self.base.n_steps)

    @property
    def problems(self) -> tuple[EnsembleProblem, ...]:
        return (self,)

    def values(self, z) -> np.ndarray:
        return self.base.values(z)

    def latent(self, values: Sequence[float]) -> np.ndarray:
        return self.base.latent(values)

    def params_at(self, z):
        return self.base.params_at(z)

    def _args(self, z):
        z, sa, params, state, idx, st = self.base._args(z)
        return z, sa, params, state, jnp.asarray(self.draws, self.dtype), idx, st

    def _nargs(self):
        return (jnp.asarray(self.target.stress, self.dtype), jnp.asarray(self.sigma_pa,
                                                                          self.dtype))

    def _kw(self, checkpoint: bool) -> dict[str, Any]:
        return {**self.base._kw(checkpoint), "batch": self.batch}

    def members(self, z) -> np.ndarray:
        """Each member's station stress (N, S) Pa at z (no derivative)."""
        return np.asarray(_eval(*self._args(z), **self._kw(False))[0])

    def curve(self, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mean station stress (S,), record strain (R + 1,), mean record stress (R + 1,))."""
        ys, e, ss = _eval(*self._args(z), **self._kw(False))
        return (np.asarray(jnp.mean(ys, axis=0)), np.asarray(e),
                np.asarray(jnp.mean(ss, axis=0)))

    def stress(self, z) -> np.ndarray:
        return self.curve(z)[0]

    def residuals(self, z) -> np.ndarray:
        """(mean - measured) / sigma at the stations (S,), one forward run per member."""
        return (self.stress(z) - np.asarray(self.target.stress)) / self.sigma_pa

    def outputs_jacobian(self, z, mode: single.Mode | None = None):
        """(residuals (S,), dr/dz (S, P), mean station stress (S,), its Jacobian (S, P))."""
        mode = mode or self.mode
        single._check_mode(mode)
        J, (out, _) = _out_jac[mode](*self._args(z), *self._nargs(),
                                     **self._kw(mode == "reverse"))
        n = self.stations.n
        out, J = np.asarray(out), np.asarray(J)
        return out[:n], J[:n], out[n:], J[n:]

    def loss_and_grad(self, z) -> tuple[float, np.ndarray, np.ndarray]:
        if self.mode == "forward":
            r, Jr, sim, _ = self.outputs_jacobian(z)
            return float(r @ r), 2.0 * Jr.T @ r, sim
        (val, (_, sim)), g = _loss_grad_rev(*self._args(z), *self._nargs(), **self._kw(True))
        return float(val), np.asarray(g, np.float64), np.asarray(sim)

    def with_noise_at(self, z) -> EnsembleProblem:
        """The same problem with s_seed (and sigma) recomputed from the members at z."""
        s_seed, sigma = noise_sigma(self.members(z), self.sigma_meas_pa, self.target_specimens)
        return dataclasses.replace(self, s_seed_pa=s_seed, sigma_pa=sigma,
                                   noise_at=tuple(float(v) for v in self.values(z)))

    def record(self, z) -> dict[str, Any]:
        """fit.json's `ensemble` entry: seeds, the noise model and the members at z (MPa)."""
        return {"seeds": list(self.seeds), "n": len(self.seeds), "batch": self.batch,
                "noise_model": "sigma_i^2 = sigma_meas^2 + s_seed,i^2 / N"
                               + (" + s_seed,i^2 / M" if self.target_specimens else ""),
                "sigma_meas_MPa": self.sigma_meas_pa / 1e6,
                "target_specimens": self.target_specimens or None,
                "noise_at": dict(zip(self.names, self.noise_at, strict=True)),
                "s_seed_MPa": (self.s_seed_pa / 1e6).tolist(),
                "sigma_MPa": (self.sigma_pa / 1e6).tolist(),
                "member_stress_MPa": (self.members(z) / 1e6).tolist(),
                "loss": "chi^2 = sum over the stations of ((mean - measured) / sigma)^2; the "
                        "loss-term weights are not used",
                "covariance": "absolute sigma x max(1, reduced chi^2)"}


def ensemble_problem(base: single.Problem, seeds: Sequence[int], z_noise, *,
                     sigma_meas_pa: float, target_specimens: int = 0,
                     batch: str = "auto") -> EnsembleProblem:
    """The ensemble problem over `seeds` built on `base`, its noise model taken at latent
    `z_noise`. sigma_meas_pa > 0 (Pa); target_specimens >= 0 (0: the measured curve's own seed
    scatter is taken to be inside sigma_meas)."""
    if not (math.isfinite(sigma_meas_pa) and sigma_meas_pa > 0):
        raise ValueError(f"--noise-mpa = {sigma_meas_pa / 1e6!r} is out of range: allowed > 0")
    if target_specimens < 0:
        raise ValueError(f"--target-specimens = {target_specimens} is out of range: allowed "
                         ">= 0")
    draws = member_draws(int(base.state.flaw_log_draw.shape[0]), seeds)
    n_st = base.stations.n
    pb = EnsembleProblem(base, tuple(int(s) for s in seeds), draws, float(sigma_meas_pa),
                         int(target_specimens), np.zeros(n_st), np.ones(n_st),
                         (), resolve_batch(batch))
    return pb.with_noise_at(z_noise)

