"""`rocksph calibrate CASE.toml --curve CURVE.csv --fit NAME,NAME,...`: fit case parameters to a
measured stress-strain curve.

NAME is a [material] / [loading] case key: cohesion_MPa, residual_cohesion_MPa,
friction_angle_deg, softening_threshold, weibull_log10_k, weibull_m, platen_friction. Start
values come from the case (or `--start NAME=VALUE`, user units). The run is the case's, with
`loading.final_strain` set to the end of the measured curve (or `--final-strain`). A hard-switch
case (model.sharpness = 0) is calibrated with the smooth model `--sharpness` (default 30).

By default a fit is a global search (35 generations of 16 CMA-ES samples, float32 runs,
`--search`, calibration/search.py; where one forward run is at most 5e6 particle-steps), then
Levenberg-Marquardt on forward differences (`--mode fd`), twice (`--multi-start 2`: the second
search with the next seed and twice the population; the lower loss kept); a larger run, up
to 2e7 particle-steps, searches 8 generations of 8 and fits once; `--search 0` (and a still
larger run) fits once from 4 screened starts. With `--noise-mpa`, a best fit that fails the
misfit test is followed by a scan of its worst-determined parameter (`--scan 25`: 51 runs 2 %
apart, the others held) and a fit from the scan's lowest point where it is lower
(calibration/scan.py). The stations end, with the run, at 1 +
`--post-drop` (0.75) times the first strain past the peak below half of it (`--window auto`,
default; calibration/parts.py) or cover the whole curve (`--window full`). `--joint
'CASE.toml;CURVE.csv;SECTION.KEY=VALUE'` adds curves that share the fitted parameters (another
loading rate, flaw angle or an intact twin), each with its own case and overrides.
`--ensemble N` fits the mean over the rock seeds material.seed .. + N - 1 of a heterogeneous
rock, weighted by the seed scatter (calibration/ensemble.py, docs/calibration.md).

Prints and writes report.txt: the table (value, std or 'unbounded', 3-sigma interval, start,
bounds, at-bound flag), chi^2 and reduced chi^2, the correlation matrix, the parameter
combinations the data determine and the warnings (calibration/report.py); every interval is
checked against the loss at its ends (calibration/interval_check.py). Writes into --out:
fit.json (all of that, the status 'converged' / 'stalled' / 'iteration limit', the loss
history, loss terms, sensitivity, the command line, every --set, the resolved case(s) and the
versions), fitted_case.toml (`rocksph run` of it reproduces the fitted curve; one per --joint
curve), the fit state file fit_state.json (resume with --resume), and the figures fit_curve.png,
loss_history.png, parameter_traces.png, sensitivity.png, residuals.png. Wired into `rocksph`
as `calibrate`; also runnable as `python -m calibration.cli`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from calibration import ensemble_cli, options, starts

__all__ = ["add_parser", "main_calibrate", "parse_args", "calibrate_case", "DEFAULT_SHARPNESS",
           "DEFAULT_ITERATIONS", "DEFAULT_SCREEN"]

DEFAULT_SHARPNESS, DEFAULT_ITERATIONS, DEFAULT_SCREEN = (
    options.DEFAULT_SHARPNESS, options.DEFAULT_ITERATIONS, options.DEFAULT_SCREEN)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `calibrate` subcommand to an argparse subparsers object."""
    p = subparsers.add_parser(
        "calibrate", help="fit case parameters to a measured stress-strain curve",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    options.add_arguments(p)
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


def _build(args: argparse.Namespace, specs, given, extra: tuple[str, ...] = ()):
    """The parts of the fit (the curve and every --joint one); `extra` case overrides are
    applied last to each."""
    from calibration import parts

    kw = dict(strain_unit=args.strain_unit, starts=given, sharpness=args.sharpness,
              n_stations=args.stations, window=args.window, mode=args.mode,
              weights=options.loss_weights(args.weight), fd_step=args.fd_step,
              post_drop=args.post_drop)
    out = [parts.build_part(args.case, args.curve, [*args.set, *extra], specs,
                            final_strain=args.final_strain, **kw)]
    out[0], specs = parts.share_tensile_rate(out[0], specs)
    for text in args.joint:
        case, curve, sets = options.parse_joint(text)
        out.append(parts.build_part(case, curve, [*args.set, *sets, *extra], specs, **kw))
    return out


def _search_problem(args: argparse.Namespace, specs, given, problem):
    """What the CMA-ES stage evaluates: the fit's own problem, or with `--search-dtype
    float32` the same curves, stations and latent coordinates built in float32."""
    from calibration import fit

    if args.search == 0 or args.search_dtype == "case" or problem.dtype == np.float32:
        return problem
    low = _build(args, specs, given, ('numerics.dtype="float32"',))
    return low[0].problem if len(low) == 1 else fit.JointProblem(tuple(p.problem for p in low))


def _fit_kwargs(args, names, label: str = "iteration") -> dict[str, Any]:
    """The options of `fit.fit` from the command line, with a progress line per iteration."""

    def progress(i: int, info: dict) -> None:
        vals = ", ".join(f"{n}={v:.5g}" for n, v in zip(names, info["values"], strict=True))
        print(f"  {label} {i}: loss {info['loss']:.4e}  {vals}", flush=True)

    return dict(method=args.method, iterations=args.iterations,
                learning_rate=args.learning_rate, optimizer=_optimizer(args),
                resume=args.resume, callback=progress)


def _optimizer(args):
    """The Optax transformation of `--method adam --schedule cosine` (None: fit's default)."""
    if args.method != "adam" or args.schedule == "constant":
        return None
    import optax

    rate = optax.cosine_decay_schedule(args.learning_rate, max(args.iterations, 1), alpha=0.05)
    return optax.adam(rate)


def _realization(args, problem, z, stats: dict[str, Any]) -> dict[str, Any] | None:
    """calibration/realization.py's spread around a fit that fails the misfit test (`stats`:
    its `misfit.statistics`); None for a fit that passes it, and with --realization 0."""
    from calibration import realization

    if not args.realization or stats["consistent"]:
        return None
    return realization.spread(problem, z, args.realization, seed=args.seed,
                              workers=starts.workers(args))


def _scan(args, problem, parts, fits, out: Path, scan_problem):
    """`--scan K` with --noise-mpa: calibration/scan.py's scan after a best fit that fails the
    misfit test (its refit from fit_state_scan.json); `fits` unchanged otherwise."""
    from calibration import fit, misfit, scan

    if not args.scan or args.ensemble or args.noise_mpa is None or misfit.at(
            parts, fits.best.z, args.noise_mpa)["consistent"]:
        return fits

    kw = _fit_kwargs(args, problem.names, "scan refit iteration")
    return scan.rescue(problem, fits, lambda z: fit.fit(
        problem, z, state_file=out / "fit_state_scan.json", **kw), points=args.scan,
        workers=starts.workers(args), scan_problem=scan_problem)


def _refit(args, problem, z0, out: Path, k: int):
    """The fit continued from z0 on a refreshed noise model (state file of refresh k)."""
    from calibration import fit

    best = fit.fit(problem, z0, state_file=out / f"fit_state_noise{k + 1}.json",
                   **_fit_kwargs(args, problem.names, "refit iteration"))
    return best, [best]


def _profile(args, problem, z, rep, specs) -> dict | None:
    """`--profile`: the profile of the worst-determined parameter (calibration/profile.py)."""
    if not args.profile:
        return None
    from calibration import profile as profiling

    k = profiling.worst_parameter(rep)
    steps = profiling.DEFAULT_STEPS[: args.profile]
    iterations = min(args.iterations, profiling.REFIT_ITERATIONS)
    print(f"profile of {specs[k].name}: {2 * len(steps)} refits of the others "
          f"({iterations} LM iterations each)")
    return profiling.profile(problem, z, k, rep["chi2"], rep["dof"], level=rep["level"],
                             offsets=[sg * d for d in steps for sg in (-1, 1)],
                             iterations=iterations, scale=rep["covariance_scale"])


def main_calibrate(args: argparse.Namespace) -> int:
    """Run the calibration described by parsed arguments; returns the exit status (0)."""
    options.check_args(args)

    from calibration import (
        analysis,
        fit,
        information,
        interval_check,
        losses,
        plots,
        report,
        scan,
        transforms,
    )
    from rocksph_jax.case import config
    from rocksph_jax.io import atomic_path

    specs = options.bounded(transforms.specs([n for n in args.fit.split(",") if n.strip()]),
                    args.bounds)
    given = transforms.parse_assignments(args.start)
    unknown = sorted(set(given) - {s.name for s in specs})
    if unknown:
        raise ValueError(f"--start {unknown}: not among the fitted parameters "
                         f"{[s.name for s in specs]}")
    parts = _build(args, specs, given)
    specs = parts[0].problem.specs
    problem = parts[0].problem if len(parts) == 1 else fit.JointProblem(
        tuple(p.problem for p in parts))
    case = parts[0].case
    x0 = transforms.params_value(parts[0].problem.params, specs, parts[0].setup.model)
    z0 = problem.latent(x0)
    if args.ensemble:
        parts, problem = ensemble_cli.from_args(args, parts, z0)
    else:
        ensemble_cli.check_unused(args)
    options.resolve_search(args, sum(p.setup.particles.n * p.setup.n_steps for p in parts))
    out = Path(args.out or f"calibrations/{case['meta']['name']}")
    out.mkdir(parents=True, exist_ok=True)
    for p in parts:
        print(f"calibrate '{p.case['meta']['name']}' on {Path(p.curve_path).name}: "
              f"{p.setup.particles.n} particles, {p.setup.n_steps} steps to strain "
              f"{p.final_strain:.5g}, sharpness {p.case['model']['sharpness']:g}, "
              f"{p.problem.stations.n} stations up to {p.problem.stations.strain[-1]:.5g}")
    print(f"fit {problem.names} by {args.method} ({args.mode} mode)")
    from calibration import misfit

    stop, restart_stats = (None, []) if args.ensemble or args.noise_mpa is None else (
        misfit.restart_rule(parts, args.noise_mpa))
    low = _search_problem(args, specs, given, problem)
    fits_done = _scan(args, problem, parts, starts.run_fits(
        args, problem, z0, out, _fit_kwargs(args, problem.names), stop, low), out, low)
    best, all_results, z_fit0 = fits_done.best, fits_done.results, fits_done.start
    if args.ensemble:
        parts, problem, best, noise = ensemble_cli.refresh(
            args, parts, problem, best, lambda pb, z, k: _refit(args, pb, z, out, k))
    r, Jz, _, _ = problem.outputs_jacobian(best.z)
    rep = report.uncertainty(specs, best.z, r, Jz, absolute_sigma=bool(args.ensemble))
    fits = [p.problem.curve(best.z) for p in parts]  # (stations, record strain, stress) each
    # each restart's test at the stated noise, in order, and whether two agreed
    restarts: dict[str, Any] = {"misfit": restart_stats, "agreed": False}
    if not args.ensemble and args.noise_mpa is not None:
        from calibration import realization

        res_mpa = misfit.residuals_mpa(parts, [y for y, _, _ in fits])
        stats = misfit.statistics(res_mpa, args.noise_mpa, len(specs))
        spread = _realization(args, problem, best.z, stats)  # None: not measured
        explained = spread is not None and realization.dominates(spread, args.noise_mpa)
        misfit.noise_check(rep, res_mpa, args.noise_mpa, len(specs),
                           realization.ADVICE if explained else misfit.ADVICE, stats)
        if spread is not None:
            realization.record(rep["misfit"], spread)
        if explained:
            rep["warnings"].append(realization.note(rep["misfit"]))
        restarts["agreed"] = misfit.agree(restart_stats)
        unconfirmed = misfit.confirmation(restart_stats)
        if unconfirmed is not None:
            rep["warnings"].append(unconfirmed)
    if fits_done.scan is not None:
        rep["warnings"].append(scan.note(fits_done.scan))
    interval_check.check_intervals(problem, best.z, rep, r, Jz)  # after the misfit test
    report.other_minima(rep, fits_done.values, fits_done.losses)
    prof = _profile(args, problem, best.z, rep, specs)
    if prof is not None:  # the refitted points: where else the loss is as low
        from calibration import profile as profiling

        report.other_minima(rep, *profiling.points(prof))
    bound = information.from_args(args, problem, best.z, starts.workers(args))
    info = analysis.analyse(problem, best.z)
    # one uncertainty everywhere: the report's (latent coordinate; NaN -> null where unbounded)
    sd = [math.nan if s is None else s for s in rep["std"]]
    info.update(laplace_std=sd, correlation=rep["correlation"],
                laplace_rel_std=[v / abs(x) if x else math.nan for v, x in zip(
                    sd, best.values, strict=True)])
    result = {
        "parameters": dict(zip(problem.names, best.values.tolist(), strict=True)),
        "start": dict(zip(problem.names, x0.tolist(), strict=True)),
        "screened_start": dict(zip(problem.names, problem.values(z_fit0).tolist(), strict=True)),
        "units": {s.name: s.unit for s in specs},
        "bounds": {s.name: [s.lo, s.hi] for s in specs},
        "std": dict(zip(problem.names, rep["std"], strict=True)),
        "interval_3sigma": dict(zip(problem.names, rep["interval"], strict=True)),
        "at_bound": dict(zip(problem.names, rep["at_bound"], strict=True)),
        "warnings": rep["warnings"], "chi2": rep["chi2"], "redchi": rep["redchi"],
        "dof": rep["dof"], "report": rep,
        "loss_history": best.history["loss"],
        "parameter_history": best.history["values"],
        "converged": bool(best.converged), "status": best.status, "message": best.message,
        "iterations": best.iterations, "loss": best.loss,
        "loss_weights": problem.problems[0].weights.as_dict(),
        "method": args.method, "mode": args.mode,
        "sharpness": float(case["model"]["sharpness"]),
        "laplace_std": dict(zip(problem.names, info["laplace_std"], strict=True)),
        "correlation": rep["correlation"],
        "sensitivity": info,
        "search": fits_done.search, "scan": fits_done.scan,
        "multi_start": [{"start": dict(zip(problem.names, q.history["values"][0], strict=True)),
                         "parameters": dict(zip(problem.names, q.values.tolist(), strict=True)),
                         "loss": q.loss, "status": q.status} for q in all_results],
        "restarts": restarts,
        **report.provenance(options.command_line(args), list(args.set)), "argv": list(sys.argv),
        "curves": [], "case": str(args.case), "curve": str(args.curve),
        "strain_unit": args.strain_unit, "resolved_case": case,
    }
    files = [out / "fit.json"]
    for k, (p, (y_fit, e_fit, s_fit)) in enumerate(zip(parts, fits, strict=True)):
        pb = p.problem
        fitted = report.fitted_case(p.case, specs, best.values, pb.params_at(best.z))
        toml = out / ("fitted_case.toml" if k == 0 else f"fitted_case_{k}.toml")
        try:
            text = config.case_to_toml(fitted)
        except ValueError as err:  # e.g. a derived log10 k beyond the case key's range
            warning = (f"the fitted parameters make an invalid case ({err}); {toml.name} is "
                       "not written")
            print(f"warning: {warning}")
            result["warnings"].append(warning)
            toml = None
        else:
            with atomic_path(toml) as tmp:
                tmp.write_text(text, encoding="utf-8")
            files.append(toml)
        result["curves"].append({
            "case": p.case_path, "curve": p.curve_path, "sets": list(p.sets),
            "resolved_case": p.case, "fitted_case_toml": None if toml is None else toml.name,
            "loss_terms": losses.loss_terms(y_fit, pb.target, pb.weights),
            "run": {"particles": p.setup.particles.n, "n_steps": p.setup.n_steps,
                    "dt_s": p.setup.dt_s, "final_strain": p.final_strain},
            "stations": {"strain": pb.stations.strain.tolist(),
                         "measured_stress_MPa": (p.station_stress / 1e6).tolist(),
                         "fitted_stress_MPa": (y_fit / 1e6).tolist()}})
        if not args.no_figures:
            sub = out if k == 0 else out / f"curve_{k}"
            sub.mkdir(exist_ok=True)
            _, e_st, s_st = pb.curve(z0)
            files += plots.plot_all(
                sub, measured=(p.measured[0], p.measured[1] / 1e6),
                curves=[(e_st, s_st / 1e6, "start"), (e_fit, s_fit / 1e6, "fitted")],
                stations=(pb.stations.strain, p.station_stress / 1e6, y_fit / 1e6),
                history=best.history, names=problem.names, units=[s.unit for s in specs],
                analysis=info, title=f"{p.case['meta']['name']}: {Path(p.curve_path).name}")
    if args.ensemble:
        result["ensemble"] = {**problem.record(best.z), "noise_history": noise}
    first = result["curves"][0]
    result.update(loss_terms=first["loss_terms"], stations=first["stations"], run=first["run"])
    if prof is not None:
        result["profile"] = prof
    if bound is not None:
        result["information"] = bound
    with atomic_path(out / "fit.json") as tmp:
        tmp.write_text(json.dumps(_jsonable(result), indent=1))
    text = report.format_report(rep, x0, specs)
    if prof is not None:
        text += "\n" + "\n".join(profiling.format_profile(prof, specs[prof["index"]].unit))
    if bound is not None:
        text += "\n" + "\n".join(information.format_lines(bound, specs))
    with atomic_path(out / "report.txt") as tmp:
        tmp.write_text(text + "\n", encoding="utf-8")
    files.append(out / "report.txt")
    print(f"{best.status} ({best.message}) after {best.iterations} iterations: loss "
          f"{best.loss:.4e}, NRMSE " + ", ".join(f"{c['loss_terms']['nrmse']:.4f}"
                                                   for c in result["curves"]))
    print(text)
    print(f"outputs in {out}/: " + ", ".join(str(p.relative_to(out)) for p in files))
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
