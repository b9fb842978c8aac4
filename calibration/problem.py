"""The differentiable sampled curve and its Jacobian, forward or reverse mode (`calibration.fit`
re-exports everything here).

`Problem` bundles one run (Model, base Params, initial State, step count), the fit parameters
(`transforms.ParamSpec`, latent z), the stations and the measured target. Its curve is the
station stress (Pa) as a function of z; two differentiation modes give the same numbers:

* `mode='forward'`: `jax.jacfwd` through `simulate` (P tangents carried with the state: memory
  flat in the step count). Gives the full curve Jacobian, hence Gauss-Newton /
  Levenberg-Marquardt and the sensitivity analysis.
* `mode='reverse'`: `simulate(..., checkpoint=True)` (one stored state per record, each record's
  inner scan recomputed) and `jax.value_and_grad` of the loss: one backward pass whatever the
  parameter count; Jacobians by `jax.jacrev` (one batched backward pass per output).
* `mode='fd'`: forward differences of the outputs at a latent step `fd_step` (P + 1 forward
  runs). Past a curve's main drop the exact derivative can be orders of magnitude larger than
  the change over any step a fit takes (crack events: docs/calibration.md, "Derivatives past
  the drop"); the difference quotient is the slope on the step's scale.

`JointProblem` stacks several problems (curves) that share the fit parameters.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from calibration import curves, losses, transforms
from calibration.transforms import ParamSpec
from rocksph_jax.sph.compile_options import jit
from rocksph_jax.sph.integrate import simulate
from rocksph_jax.sph.state import Model, Params, State

__all__ = ["Mode", "Problem", "JointProblem", "raw_specs", "sampled_curve", "curve_jacobian"]

Mode = Literal["forward", "reverse", "fd"]
_STATIC = ("model", "n_steps", "fields", "checkpoint")


# ---- pure traced functions (module level: one compile per shape and static configuration) ----
# Static: Model, step count, the Params field names and the checkpoint flag; the transforms'
# numbers (`transforms.SpecArrays`), stations, target and weights are traced, so raw-field
# Jacobians, fits with other bounds and new targets of the same shapes reuse one compile.
def _run_curve(z, sa, params, state, idx, st, *, model, n_steps, fields, checkpoint):
    """(station stress (S,) Pa, origin-extended record strain and stress (R + 1,))."""
    x = transforms.from_latent(sa, z)
    p = transforms.apply(params, fields, x * sa.si_factor, model, sa.ref_rate)
    _, rec = simulate(model, p, state, n_steps, checkpoint=checkpoint)
    e, s = curves.extended_curve(model, rec)
    return curves.sample(e, s, idx, st), e, s


def _stress(*a, **k):
    return _run_curve(*a, **k)[0]


def _outputs(z, sa, params, state, idx, st, target, weights, **k):
    """Residuals (M,) and station stress (S,) stacked into one vector (M + S,)."""
    sim = _stress(z, sa, params, state, idx, st, **k)
    out = jnp.concatenate([losses.residuals(sim, target, weights), sim])
    return out, out


def _loss(z, sa, params, state, idx, st, target, weights, **k):
    sim = _stress(z, sa, params, state, idx, st, **k)
    r = losses.residuals(sim, target, weights)
    return jnp.sum(r * r), (r, sim)


_eval = jit(_run_curve, static_argnames=_STATIC)
_out_jac = {"forward": jit(jax.jacfwd(_outputs, has_aux=True), static_argnames=_STATIC),
            "reverse": jit(jax.jacrev(_outputs, has_aux=True), static_argnames=_STATIC)}
_loss_grad_rev = jit(jax.value_and_grad(_loss, has_aux=True), static_argnames=_STATIC)


def raw_specs(fields: Sequence[str]) -> tuple[ParamSpec, ...]:
    """Identity specs on Params fields (SI values, no transform): z is the SI value itself."""
    names = {f.name for f in dataclasses.fields(Params)} | {transforms.tensile.FIELD}
    bad = [f for f in fields if f not in names]
    if bad:
        raise ValueError(f"unknown Params field(s) {bad}; allowed: {sorted(names)}")
    return tuple(ParamSpec(f, f, "", "SI", 1.0, 0.0, math.inf, "identity", 1.0) for f in fields)


def _check_mode(mode: str) -> None:
    if mode not in ("forward", "reverse", "fd"):
        raise ValueError(f"mode = {mode!r} is out of range: allowed 'forward', 'reverse' or 'fd'")


def _dummy_target(stations: curves.Stations, dtype) -> losses.Target:
    one, ones = jnp.ones((), dtype), jnp.ones(stations.n, dtype)
    return losses.Target(strain=jnp.asarray(stations.strain, dtype), stress=ones, mask=ones,
                         peak=one, peak_strain=one, modulus=one, post=ones, tail=ones,
                         drop_strain=one, residual=one, energy=one)


def sampled_curve(model: Model, params: Params, state: State, n_steps: int,
                  stations: curves.Stations) -> np.ndarray:
    """Station stress (S,) Pa of one run (no derivative)."""
    return Problem.raw(model, params, state, n_steps, stations, ()).stress(np.zeros(0))


def curve_jacobian(model: Model, params: Params, state: State, n_steps: int,
                   stations: curves.Stations, fields: Sequence[str], mode: Mode = "forward"
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Station stress (S,) Pa and its Jacobian (S, P) w.r.t. the Params `fields` (Pa per SI unit
    of each field), by forward mode or by checkpointed reverse mode."""
    pb = Problem.raw(model, params, state, n_steps, stations, fields, mode)
    z = transforms.params_value(params, pb.specs, model)
    return pb.stress_jacobian(z)


@dataclasses.dataclass(frozen=True, eq=False)
class Problem:
    """One calibration problem: run, fit parameters, stations, target and loss weights."""

    model: Model
    params: Params
    state: State
    n_steps: int
    specs: tuple[ParamSpec, ...]
    stations: curves.Stations
    target: losses.Target
    weights: losses.LossWeights = dataclasses.field(default_factory=losses.LossWeights)
    mode: Mode = "forward"
    fd_step: float = 0.02  # latent step of mode 'fd' (~2 % of a log-scaled parameter)

    def __post_init__(self) -> None:
        _check_mode(self.mode)
        if not 0 < self.fd_step <= 1:
            raise ValueError(f"fd_step = {self.fd_step!r} is out of range: allowed (0, 1]")

    @staticmethod
    def raw(model: Model, params: Params, state: State, n_steps: int,
            stations: curves.Stations, fields: Sequence[str], mode: Mode = "forward") -> Problem:
        """A problem on raw Params fields (z = SI values) with a placeholder target."""
        if mode == "fd":
            raise ValueError("mode 'fd' steps the latent coordinate: not for raw SI fields")
        return Problem(model, params, state, n_steps, raw_specs(fields), stations,
                       _dummy_target(stations, params.dt_s.dtype), mode=mode)

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.specs]

    @property
    def dtype(self):
        return self.params.dt_s.dtype

    @property
    def problems(self) -> tuple[Problem, ...]:
        return (self,)

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(s.field for s in self.specs)

    def _args(self, z):
        dt = self.params.dt_s.dtype
        # strong-typed 0-d leaves: a python float put in with `params.replace` would be a new
        # abstract type (weak) and recompile every traced function
        params = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), self.params)
        return (jnp.asarray(z, dt), transforms.spec_arrays(self.specs, dt), params,
                self.state, jnp.asarray(self.stations.index),
                jnp.asarray(self.stations.strain, dt))

    def _targs(self):
        dt = self.params.dt_s.dtype
        cast = lambda a: jnp.asarray(a, dt)  # noqa: E731
        return (jax.tree_util.tree_map(cast, self.target),
                jax.tree_util.tree_map(cast, self.weights))

    def _kw(self, checkpoint: bool) -> dict[str, Any]:
        return dict(model=self.model, n_steps=self.n_steps, fields=self.fields,
                    checkpoint=checkpoint)

    def values(self, z) -> np.ndarray:
        """User-unit parameter values of latent z (host float64)."""
        return transforms.from_latent_np(self.specs, z)

    def params_at(self, z) -> Params:
        """The Params of latent z (host: what a fitted case writes)."""
        x = jnp.asarray(self.values(z) * [s.si_factor for s in self.specs], self.dtype)
        rates = jnp.asarray([s.ref_rate_1_s for s in self.specs], self.dtype)
        return transforms.apply(self.params, self.fields, x, self.model, rates)

    def latent(self, values: Sequence[float]) -> np.ndarray:
        return transforms.to_latent(self.specs, values)

    def stress(self, z) -> np.ndarray:
        """Station stress (S,) Pa at z."""
        return np.asarray(_eval(*self._args(z), **self._kw(False))[0])

    def curve(self, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(station stress (S,) Pa, record strain (R + 1,), record stress (R + 1,) Pa) at z,
        the records with the origin first (same compiled run as `stress`)."""
        y, e, s = _eval(*self._args(z), **self._kw(False))
        return np.asarray(y), np.asarray(e), np.asarray(s)

    def residuals(self, z) -> np.ndarray:
        """Residuals r (M,) at z from one forward run (no derivative): what a Levenberg-Marquardt
        trial step needs before it is accepted."""
        return self.residuals_of(self.stress(z))

    def outputs_jacobian(self, z, mode: Mode | None = None):
        """(residuals r (M,), dr/dz (M, P), station stress (S,), dstress/dz (S, P))."""
        mode = mode or self.mode
        _check_mode(mode)
        if mode == "fd":
            return self._fd_outputs_jacobian(np.asarray(z, np.float64))
        J, out = _out_jac[mode](*self._args(z), *self._targs(), **self._kw(mode == "reverse"))
        m = self.stations.n + losses.N_EXTRA
        out, J = np.asarray(out), np.asarray(J)
        return out[:m], J[:m], out[m:], J[m:]

    def _fd_outputs_jacobian(self, z: np.ndarray):
        """`outputs_jacobian` by forward differences of latent step `fd_step` (P + 1 runs)."""
        def outputs(zz):
            y = self.stress(zz)
            return self.residuals_of(y), y

        r0, y0 = outputs(z)
        cols = [outputs(z + self.fd_step * e) for e in np.eye(z.size)]
        Jr = np.stack([(r - r0) / self.fd_step for r, _ in cols], axis=1)
        Jy = np.stack([(y - y0) / self.fd_step for _, y in cols], axis=1)
        return r0, Jr, y0, Jy

    def residuals_of(self, stress_pa: np.ndarray) -> np.ndarray:
        """Residuals (M,) of a station stress (S,) Pa against this problem's target."""
        sim = jnp.asarray(stress_pa, self.dtype)
        return np.asarray(losses.residuals(sim, *self._targs()), np.float64)

    def stress_jacobian(self, z, mode: Mode | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Station stress (S,) Pa and d stress / d z (S, P)."""
        _, _, y, J = self.outputs_jacobian(z, mode)
        return y, J

    def loss_and_grad(self, z) -> tuple[float, np.ndarray, np.ndarray]:
        """(loss, d loss / d z (P,), station stress (S,)): 2 J^T r of `outputs_jacobian` in
        forward and fd mode, one checkpointed backward pass in reverse mode."""
        if self.mode != "reverse":
            r, Jr, sim, _ = self.outputs_jacobian(z)
            return float(r @ r), 2.0 * Jr.T @ r, sim
        (val, (_, sim)), g = _loss_grad_rev(*self._args(z), *self._targs(), **self._kw(True))
        return float(val), np.asarray(g, np.float64), np.asarray(sim)


@dataclasses.dataclass(frozen=True, eq=False)
class JointProblem:
    """Several problems (curves: other loading rates, specimens, resolutions) sharing one set
    of fit parameters: residuals and Jacobians are stacked, losses and gradients summed."""

    parts: tuple[Problem, ...]

    def __post_init__(self) -> None:
        if not self.parts:
            raise ValueError("JointProblem: no problem given")
        if any(p.specs != self.parts[0].specs for p in self.parts):
            raise ValueError("JointProblem: every problem must fit the same parameters")

    names = property(lambda self: self.parts[0].names)
    specs = property(lambda self: self.parts[0].specs)
    dtype = property(lambda self: self.parts[0].dtype)
    problems = property(lambda self: self.parts)

    def values(self, z) -> np.ndarray:
        return self.parts[0].values(z)

    def latent(self, values: Sequence[float]) -> np.ndarray:
        return self.parts[0].latent(values)

    def residuals(self, z) -> np.ndarray:
        return np.concatenate([p.residuals(z) for p in self.parts])

    def outputs_jacobian(self, z, mode: Mode | None = None):
        outs = [p.outputs_jacobian(z, mode) for p in self.parts]
        return tuple(np.concatenate([o[k] for o in outs]) for k in range(4))

    def loss_and_grad(self, z) -> tuple[float, np.ndarray, np.ndarray]:
        outs = [p.loss_and_grad(z) for p in self.parts]
        return (sum(o[0] for o in outs), np.sum([o[1] for o in outs], axis=0),
                np.concatenate([o[2] for o in outs]))
