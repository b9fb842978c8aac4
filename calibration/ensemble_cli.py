"""The `rocksph calibrate` options and glue of an ensemble fit (`--ensemble N`; the problem and
its noise model are `calibration.ensemble`). Importing this module does not import jax: the
options are added when the command line is built.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

__all__ = ["add_arguments", "from_args", "refresh", "check_unused"]


def add_arguments(p) -> None:
    """The ensemble options of `rocksph calibrate` (argparse parser `p`)."""
    p.add_argument("--ensemble", type=int, default=0, metavar="N",
                   help="fit the mean over the rock seeds material.seed .. material.seed + N - "
                        "1 (heterogeneity 'weibull'), weighted by the noise model sigma^2 = "
                        "sigma_meas^2 + s_seed^2 / N (0: one run, default)")
    p.add_argument("--noise-mpa", type=float, default=None, metavar="SIGMA",
                   help="the measured curve's noise per point (MPa): the fit's misfit is tested "
                        "against it (intervals unbounded when reduced chi^2 > 1.5); with "
                        "--ensemble the noise model's sigma_meas (default 1 %% of the peak)")
    p.add_argument("--target-specimens", type=int, default=0, metavar="M",
                   help="with --ensemble: the measured curve is the mean of M specimens, each "
                        "one draw of the rock: adds s_seed^2 / M (0: none, default)")
    p.add_argument("--noise-refresh", type=int, default=1, metavar="K",
                   help="with --ensemble: recompute s_seed at the fitted point and refit from "
                        "there, K times (1, default; 0: s_seed of the start point)")
    p.add_argument("--ensemble-batch", choices=("auto", "vmap", "map"), default="auto",
                   help="members vmapped (vmap) or one after another (map); auto: vmap on an "
                        "accelerator, map on CPU")


def from_args(args, parts: list, z0) -> tuple[list, Any]:
    """`--ensemble N`: the first part's problem as an `ensemble.EnsembleProblem` (noise model
    at latent z0). Returns (parts, problem)."""
    from calibration import ensemble

    n = args.ensemble
    if args.joint:
        raise ValueError("--ensemble with --joint is not implemented: allowed one curve")
    if args.weight:
        raise ValueError(f"--weight {args.weight[0]!r} with --ensemble: the ensemble loss is "
                         "the stations' chi^2 (no loss-term weights); allowed none")
    if args.noise_refresh < 0:
        raise ValueError(f"--noise-refresh = {args.noise_refresh} is out of range: allowed >= 0")
    part = parts[0]
    ensemble.check_case(part.case, n)
    s0 = int(part.case["material"]["seed"])
    peak = float(np.max(part.station_stress))
    sigma = (args.noise_mpa * 1e6 if args.noise_mpa is not None
             else ensemble.DEFAULT_NOISE_FRACTION * peak)
    pb = ensemble.ensemble_problem(part.problem, range(s0, s0 + n), z0, sigma_meas_pa=sigma,
                          target_specimens=args.target_specimens, batch=args.ensemble_batch)
    print(f"ensemble of {n} seeds {s0}..{s0 + n - 1} ({pb.batch}); noise model sigma^2 = "
          f"sigma_meas^2 + s_seed^2 / {n}" + (f" + s_seed^2 / {args.target_specimens}"
                                              if args.target_specimens else "")
          + f", sigma_meas {sigma / 1e6:.4g} MPa, s_seed up to "
          f"{np.max(pb.s_seed_pa) / 1e6:.4g} MPa at the start")
    return [dataclasses.replace(part, problem=pb)], pb


def refresh(args, parts: list, pb, best, refit) -> tuple[list, Any, Any, list]:
    """`--noise-refresh K`: K times, s_seed recomputed at the fitted point and the fit
    continued from there by `refit(problem, z0, k)` -> (best, results). Returns (parts,
    problem, best, the noise model's history)."""
    history = [{"at": dict(zip(pb.names, pb.noise_at, strict=True)),
                "sigma_MPa": (pb.sigma_pa / 1e6).tolist(), "loss": best.loss}]
    for k in range(args.noise_refresh):
        pb = pb.with_noise_at(best.z)
        print(f"noise model refreshed at the fit ({k + 1}/{args.noise_refresh}): s_seed up to "
              f"{np.max(pb.s_seed_pa) / 1e6:.4g} MPa; refitting")
        best, _ = refit(pb, best.z, k)
        history.append({"at": dict(zip(pb.names, pb.noise_at, strict=True)),
                        "sigma_MPa": (pb.sigma_pa / 1e6).tolist(), "loss": best.loss})
    return [dataclasses.replace(parts[0], problem=pb)], pb, best, history


def check_unused(args) -> None:
    """The ensemble options without `--ensemble`: one line naming the option."""
    if args.noise_mpa is not None and not args.noise_mpa > 0:
        raise ValueError(f"--noise-mpa = {args.noise_mpa} is out of range: allowed > 0 (MPa)")
    for opt, val, default in (("--target-specimens", args.target_specimens, 0),):
        if val != default:
            raise ValueError(f"{opt} = {val} without --ensemble: allowed only with --ensemble N "
                             "(N >= 2)")
