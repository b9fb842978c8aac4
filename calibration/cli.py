"""`rocksph calibrate CASE.toml --curve CURVE.csv --fit NAME,NAME,...`: fit case parameters to a
measured stress-strain curve.

NAME is a [material] / [loading] case key: cohesion_MPa, residual_cohesion_MPa,
friction_angle_deg, softening_threshold, weibull_log10_k, weibull_m, platen_friction. Start
values come from the case (or `--start NAME=VALUE`, user units). The run is the case's, with
`loading.final_strain` set to the end of the measured curve (or `--final-strain`). A hard-switch
case (model.sharpness = 0) is calibrated with the smooth model `--sharpness` (default 30).

Writes into --out: fit.json (parameters, start values, units, loss history, convergence,
iterations, loss terms, sensitivity, correlation matrix, Laplace standard deviations), the fit
state file fit_state.json (resume with --resume), and the figures fit_curve.png,
loss_history.png, parameter_traces.png, sensitivity.png. Wired into `rocksph` as `calibrate`;
also runnable as `python -m calibration.cli`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["add_parser", "main_calibrate", "parse_args", "calibrate_case", "DEFAULT_SHARPNESS"]

DEFAULT_SHARPNESS = 30.0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `calibrate` subcommand to an argparse subparsers object."""
    p = subparsers.add_parser(
        "calibrate", help="fit case parameters to a measured stress-strain curve",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("case", help="case TOML file (specimen, flaws, known constants)")
    p.add_argument("--curve", required=True,
                   help="measured curve: CSV / WebPlotDigitizer export, axial strain and axial "
                        "stress in MPa, compression positive")
    p.add_argument("--strain-unit", choices=("fraction", "percent"), default="fraction",
                   help="unit of the curve's strain column (default fraction)")
    p.add_argument("--fit", required=True, metavar="NAME,NAME,...",
                   help="case keys to fit, e.g. cohesion_MPa,weibull_m")
    p.add_argument("--start", action="append", default=[], metavar="NAME=VALUE",
                   help="start value of a fitted parameter in its case unit (repeatable)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a case key (repeatable)")
    p.add_argument("--iterations", type=int, default=30, help="optimiser iterations (30)")
    p.add_argument("--method", choices=("adam", "lm"), default="adam",
                   help="adam (Optax, default) or lm (Levenberg-Marquardt, forward mode)")
    p.add_argument("--mode", choices=("forward", "reverse"), default="forward",
                   help="derivatives by jax.jacfwd (default) or checkpointed reverse mode")
    p.add_argument("--learning-rate", type=float, default=0.05,
                   help="Adam step in latent units (0.05 ~ 5 %% of a log-like parameter)")
    p.add_argument("--stations", type=int, default=32,
                   help="strain stations compared (32, equally spaced over the common range)")
    p.add_argument("--sharpness", type=float, default=None,
                   help=f"model.sharpness of the fit (default: the case's, or "
                        f"{DEFAULT_SHARPNESS:g} for a hard-switch case; 0 keeps hard switches)")
    p.add_argument("--final-strain", type=float, default=None,
                   help="run to this axial strain (default: the curve's last strain)")
    p.add_argument("--multi-start", type=int, default=1, metavar="K",
                   help="K starts: the given one and K-1 random latent perturbations")
    p.add_argument("--spread", type=float, default=0.3,
                   help="latent spread of the random starts (0.3 ~ 30 %%)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    p.add_argument("--resume", action="store_true",
                   help="continue from DIR/fit_state.json (same options)")
    p.add_argument("--no-figures", action="store_true", help="write fit.json only")
    p.add_argument("--out", default=None, help="output folder (default calibrations/<case>)")
    p.set_defaults(func=main_calibrate)
    return p


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse `calibrate` arguments standalone (argv without the subcommand name)."""
    root = argparse.ArgumentParser(prog="rocksph")
    sub = root.add_subparsers(dest="command", required=True)
    add_parser(sub)
    return root.parse_args(["calibrate", *(argv or [])])


def _jsonable(obj: Any) -> Any:
    """nan / inf -> None (JSON has neither); numpy -> python."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _check_args(args: argparse.Namespace) -> None:
    if args.iterations < 0:
        raise ValueError(f"--iterations = {args.iterations} is out of range: allowed >= 0")
    if args.stations < 4:
        raise ValueError(f"--stations = {args.stations} is out of range: allowed >= 4")
    if args.multi_start < 1:
        raise ValueError(f"--multi-start = {args.multi_start} is out of range: allowed >= 1")
    if not args.learning_rate > 0:
        raise ValueError(f"--learning-rate = {args.learning_rate} is out of range: allowed > 0")
    if args.sharpness is not None and args.sharpness < 0:
        raise ValueError(f"--sharpness = {args.sharpness} is out of range: allowed >= 0")
    if args.final_strain is not None and not 0 < args.final_strain <= 0.2:
        raise ValueError(f"--final-strain = {args.final_strain} is out of range: allowed "
                         "(0, 0.2]")


def main_calibrate(args: argparse.Namespace) -> int:
    """Run the calibration described by parsed arguments; returns the exit status (0)."""
    _check_args(args)
    import jax

    from calibration import analysis, curves, fit, losses, plots, transforms
    from rocksph_jax.case import config
    from rocksph_jax.io import atomic_path
    from rocksph_jax.sph import integrate

    specs = transforms.specs([n for n in args.fit.split(",") if n.strip()])
    starts = transforms.parse_assignments(args.start)
    unknown = sorted(set(starts) - {s.name for s in specs})
    if unknown:
        raise ValueError(f"--start {unknown}: not among the fitted parameters "
                         f"{[s.name for s in specs]}")
    e_meas, s_meas = curves.load_curve(args.curve, args.strain_unit)
    # the curve's last strain, a hair less so that rounding in the file cannot add a record
    final = (args.final_strain if args.final_strain is not None
             else float(np.max(e_meas)) * (1.0 - 1e-6))
    sets = list(args.set) + [f"loading.final_strain={final!r}"]
    sets += [f"{transforms.spec(k).section}.{k}={v!r}" for k, v in starts.items()]
    case = config.load_case(args.case, sets)
    sharp = args.sharpness
    if sharp is None:
        sharp = case["model"]["sharpness"] or DEFAULT_SHARPNESS
    case["model"]["sharpness"] = float(sharp)
    if case["numerics"]["dtype"] == "float64" and not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
    setup = config.build(case)
    model, params = setup.model, setup.params
    state = integrate.initial_state(model, params, setup.particles.X0,
                                    setup.particles.edge_weight)
    rec = curves.record_strains(model, params, setup.n_steps)
    lo, hi = curves.common_range(e_meas, rec)
    stations = curves.make_stations(curves.station_grid(lo, hi, args.stations), rec)
    meas_st = curves.resample(e_meas, s_meas, stations.strain)
    target = losses.make_target(stations.strain, meas_st)
    problem = fit.Problem(model, params, state, setup.n_steps, specs, stations, target,
                          mode=args.mode)
    x0 = transforms.params_value(params, specs)
    z0 = problem.latent(x0)
    out = Path(args.out or f"calibrations/{case['meta']['name']}")
    out.mkdir(parents=True, exist_ok=True)
    print(f"calibrate '{case['meta']['name']}': {setup.particles.n} particles, "
          f"{setup.n_steps} steps to strain {final:.5g}, sharpness {sharp:g}, "
          f"{stations.n} stations, fit {problem.names} by {args.method} ({args.mode} mode)")

    def progress(i: int, info: dict) -> None:
        vals = ", ".join(f"{n}={v:.5g}" for n, v in zip(problem.names, info["values"],
                                                         strict=True))
        print(f"  iteration {i}: loss {info['loss']:.4e}  {vals}", flush=True)

    kw = dict(method=args.method, iterations=args.iterations,
              learning_rate=args.learning_rate, resume=args.resume, callback=progress)
    start_list = fit.random_starts(z0, args.multi_start, args.spread, args.seed)
    if args.multi_start == 1:
        best = fit.fit(problem, z0, state_file=out / "fit_state.json", **kw)
        all_results = [best]
    else:
        best, all_results = fit.multi_start(problem, start_list,
                                            state_file=out / "fit_state.json", **kw)
    info = analysis.analyse(problem, best.z)
    y_fit, e_fit, s_fit = problem.curve(best.z)
    y_start, e_start, s_start = problem.curve(z0)
    terms = losses.loss_terms(y_fit, target, problem.weights)
    result = {
        "parameters": dict(zip(problem.names, best.values.tolist(), strict=True)),
        "start": dict(zip(problem.names, x0.tolist(), strict=True)),
        "units": {s.name: s.unit for s in specs},
        "bounds": {s.name: [s.lo, s.hi] for s in specs},
        "loss_history": best.history["loss"],
        "parameter_history": best.history["values"],
        "converged": bool(best.converged),
        "message": best.message,
        "iterations": best.iterations,
        "loss": best.loss,
        "loss_terms": terms,
        "loss_weights": problem.weights.as_dict(),
        "method": args.method, "mode": args.mode, "sharpness": float(sharp),
        "laplace_std": dict(zip(problem.names, info["laplace_std"], strict=True)),
        "correlation": info["correlation"],
        "sensitivity": info,
        "stations": {"strain": stations.strain.tolist(), "measured_stress_MPa":
                     (meas_st / 1e6).tolist(), "fitted_stress_MPa": (y_fit / 1e6).tolist()},
        "multi_start": [{"start": dict(zip(problem.names, r.history["values"][0], strict=True)),
                         "parameters": dict(zip(problem.names, r.values.tolist(), strict=True)),
                         "loss": r.loss, "converged": r.converged} for r in all_results],
        "case": str(args.case), "curve": str(args.curve), "strain_unit": args.strain_unit,
        "run": {"particles": setup.particles.n, "n_steps": setup.n_steps, "dt_s": setup.dt_s,
                "final_strain": final},
    }
    with atomic_path(out / "fit.json") as tmp:
        tmp.write_text(json.dumps(_jsonable(result), indent=1))
    files = [out / "fit.json"]
    if not args.no_figures:
        files += plots.plot_all(
            out, measured=(e_meas, s_meas / 1e6),
            curves=[(e_start, s_start / 1e6, "start"), (e_fit, s_fit / 1e6, "fitted")],
            stations=(stations.strain, meas_st / 1e6), history=best.history,
            names=problem.names, units=[s.unit for s in specs], analysis=info,
            title=f"{case['meta']['name']}: {Path(args.curve).name}")
    vals = ", ".join(f"{n} = {v:.5g} +- {sd:.2g} {u}" for n, v, sd, u in zip(
        problem.names, best.values, info["laplace_std"], [s.unit for s in specs], strict=True))
    print(f"{'converged' if best.converged else 'not converged'} ({best.message}) after "
          f"{best.iterations} iterations: loss {best.loss:.4e}, NRMSE {terms['nrmse']:.4f}; {vals}")
    print(f"outputs in {out}/: " + ", ".join(p.name for p in files))
    return 0


def calibrate_case(case: dict, argv: list[str], out: str | Path) -> int:
    """Write a (raw or resolved) case dict to `out`/case.toml and calibrate it with the
    `calibrate` options `argv` (everything but CASE and --out). Used by the experiment scripts."""
    from rocksph_jax.case import config
    from rocksph_jax.io import atomic_path

    out = Path(out)
    path = out / "case.toml"
    with atomic_path(path) as tmp:
        tmp.write_text(config.case_to_toml(case), encoding="utf-8")
    return main_calibrate(parse_args([str(path), "--out", str(out), *argv]))


if __name__ == "__main__":
    try:
        sys.exit(main_calibrate(parse_args(sys.argv[1:])))
    except (ValueError, OSError) as err:
        print(f"rocksph calibrate: error: {err}", file=sys.stderr)
        sys.exit(2)
