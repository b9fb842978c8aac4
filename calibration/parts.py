"""One curve of a calibration: its case, run, stations and target (`rocksph calibrate` builds one
per curve; several share the fit parameters in a `JointProblem`).

A part is a case file with its own `--set` overrides and a measured curve. The run goes to the
end of the curve (or `final_strain`), the smooth model of `sharpness` replaces hard switches,
and the stations cover the curve's range: `window='auto'` ends them (and the run) shortly after
the main drop (`station_window`), `'full'` keeps the whole common range.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from calibration import curves, fit, losses, tensile, transforms
from calibration.options import DEFAULT_POST_DROP, DEFAULT_SHARPNESS

__all__ = ["Part", "build_part", "station_window", "share_tensile_rate", "DEFAULT_SHARPNESS",
           "POST_DROP_FRACTION"]

# the auto window ends at the main drop's strain times (1 + POST_DROP_FRACTION)
POST_DROP_FRACTION = DEFAULT_POST_DROP


@dataclasses.dataclass(frozen=True, eq=False)
class Part:
    """A built curve: resolved case, setup, problem, measured curve (strain, stress Pa) and the
    measured stress at the stations (Pa)."""

    case_path: str
    curve_path: str
    sets: tuple[str, ...]
    case: dict[str, Any]
    setup: Any
    problem: fit.Problem
    measured: tuple[np.ndarray, np.ndarray]
    station_stress: np.ndarray
    final_strain: float


def station_window(strain: np.ndarray, stress_pa: np.ndarray,
                   post: float = POST_DROP_FRACTION) -> float:
    """End strain (fraction) of the stations: the main drop (largest fall of stress between
    neighbouring samples after the peak, or the peak if the curve never falls) plus `post` x its
    strain, capped at the curve's end."""
    e, s = np.asarray(strain, np.float64), np.asarray(stress_pa, np.float64)
    k = int(np.argmax(s))
    if k + 1 >= len(s):
        return float(e[-1])
    # main drop: where the curve has lost half of its peak for the first time after the peak
    below = np.flatnonzero(s[k:] < 0.5 * s[k])
    e_drop = float(e[k + below[0]]) if below.size else float(e[-1])
    return float(min(e[-1], e_drop * (1.0 + post)))


def build_part(case_path: str | Path, curve_path: str | Path, sets: Sequence[str],
               specs: Sequence[transforms.ParamSpec], *, strain_unit: str = "fraction",
               starts: dict[str, float] | None = None, final_strain: float | None = None,
               sharpness: float | None = None, n_stations: int = 32, window: str = "full",
               mode: str = "forward", weights: losses.LossWeights | None = None,
               fd_step: float = 0.02, post_drop: float | None = None) -> Part:
    """Build one part (see the module doc). `starts` (user units) override the case's values
    of fitted parameters; `weights` of the loss terms (default `losses.LossWeights()`);
    `fd_step` the latent step of mode 'fd'; `post_drop` the auto window's reach past the main
    drop (fraction of its strain, default POST_DROP_FRACTION)."""
    import jax

    from rocksph_jax.case import config
    from rocksph_jax.sph import integrate

    if window not in ("auto", "full"):
        raise ValueError(f"--window = {window!r} is out of range: allowed 'auto' or 'full'")
    e_meas, s_meas = curves.load_curve(curve_path, strain_unit)
    post = POST_DROP_FRACTION if post_drop is None else post_drop
    e_end = station_window(e_meas, s_meas, post) if window == "auto" else float(np.max(e_meas))
    # the run ends at the window (a hair less so that rounding in the file cannot add a record)
    final = final_strain if final_strain is not None else e_end * (1.0 - 1e-6)
    all_sets = list(sets) + [f"loading.final_strain={final!r}"]
    starts = dict(starts or {})
    strength = starts.pop("tensile_strength_MPa", None)  # not a case key: sets log10 k below
    all_sets += [f"{transforms.spec(k).section}.{k}={v!r}" for k, v in starts.items()]
    case = config.load_case(case_path, all_sets)
    sharp = sharpness if sharpness is not None else (case["model"]["sharpness"]
                                                     or DEFAULT_SHARPNESS)
    case["model"]["sharpness"] = float(sharp)
    if case["numerics"]["dtype"] == "float64" and not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
    setup = config.build(case)
    params = setup.params
    if strength is not None:
        params = transforms.apply(params, [tensile.FIELD], np.asarray([strength * 1e6]),
                                  setup.model)
    state = integrate.initial_state(setup.model, params, setup.particles.X0,
                                    setup.particles.edge_weight, seed=setup.seed)
    rec = curves.record_strains(setup.model, setup.params, setup.n_steps)
    lo, hi = curves.common_range(e_meas[e_meas <= e_end * (1 + 1e-9)], rec)
    stations = curves.make_stations(curves.station_grid(lo, hi, n_stations), rec)
    meas_st = curves.resample(e_meas, s_meas, stations.strain)
    target = losses.make_target(stations.strain, meas_st)
    problem = fit.Problem(setup.model, params, state, setup.n_steps, tuple(specs),
                          stations, target, weights or losses.LossWeights(), mode=mode,
                          fd_step=fd_step)
    return Part(str(case_path), str(curve_path), tuple(sets), case, setup, problem,
                (e_meas, s_meas), meas_st, final)


def share_tensile_rate(part: Part, specs: Sequence[transforms.ParamSpec]
                       ) -> tuple[Part, tuple[transforms.ParamSpec, ...]]:
    """Fix the tensile strength's strain rate at `part`'s axial strain rate (1/s) in the specs,
    so that every curve of a joint fit reads the same sigma_t (and one log10 k)."""
    if not any(s.field == tensile.FIELD for s in specs):
        return part, tuple(specs)
    rate = float(tensile.reference_rate(part.setup.model, part.problem.params))
    new = tuple(dataclasses.replace(s, ref_rate_1_s=rate) if s.field == tensile.FIELD else s
                for s in specs)
    return dataclasses.replace(part, problem=dataclasses.replace(part.problem, specs=new)), new
