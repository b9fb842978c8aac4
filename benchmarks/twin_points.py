"""The calibration twins' loss at given points: realization spread and the interval check (no fits).

    python benchmarks/twin_points.py --scenes issue --realization=0,0,0,0 \
        --realization=-7.10,50.2,2.18,18.6 [--samples 8] [--radius 0.002] [--json]
    python benchmarks/twin_points.py --scenes issue --interval-check=0.69,-4.91,1.54,-0.86
    python benchmarks/twin_points.py --scenes issue --information=0,0,0,0 [--step 0.05]

Points are given as relative errors (%) of cohesion_MPa, softening_threshold,
tensile_strength_MPa and weibull_m against the truth, on the noisy target of
benchmarks/calibration.py (same scenes, same --work folder and --noise-mpa, float64).

--realization E: the fit's loss and the station curve at the point and at --samples points
around it, each at a seeded random latent offset of norm --radius (0.002: ~0.1 % of each
parameter). Printed: the loss at the point and over the samples (mean, min, max), the station
RMS misfit (MPa) against the target of the point, of each sample and of the samples' mean
curve, and the samples' station std (MPa, ddof 1) before and after the measured peak. Where
the std past the peak exceeds the stated noise, the curve there is one realization of a crack
sequence that a 0.1 % change replaces: one run's stations there cannot rank two points, the
mean over such realizations can (docs/calibration.md, "The ~800-particle twin: one
realization past the drop").

--bins N[,M...] (with --realization): each run also scored by the loss of its curve's means
over N equal strain bins (the record curve integrated per bin, the noisy target's rows the
same way; squared MPa) against the first point's: is a binned curve steadier than the stations
under the crack sequence? Printed per point: the loss at the point and over the samples, and
min(samples) / max(first point's samples), > 1 where one run separates the point from the first.

--set KEY=VALUE (repeatable): a case override appended to the scene's, with its own work
folder (as in benchmarks/calibration.py), e.g. `--set model.damage_length_mm=1.84`.

--interval-check E: the report's Laplace intervals at the point (forward-mode Jacobian) and the
check of calibration/interval_check.py: the loss's rise at both ends of each interval against
its quadratic model's, whether the interval covers the truth, and the flag the check sets.

--information E: how well can one noisy curve determine the parameters at that point, whatever
the optimiser? calibration/information.py's Cramer-Rao bound (the trend J from central
differences of the mean curve over --samples realizations at +- --step latent; the stations'
covariance C) with three C: the stated noise alone (a curve the model reproduces exactly, as a
twin target at its own realization), and noise plus the realization covariance of 2 x --samples
runs around the point (shrunk half-way to its diagonal; and its diagonal alone), as a measured
curve is another realization of the crack sequence. Printed per parameter: the bound's std (%)
and the chance that an estimate with that normal error lands within 5 %, alone and for the first
three parameters together, for the stations up to the measured peak and for all of them; and
the differences against the forward-mode Jacobian before the peak. The differences' own noise
is removed from the Fisher matrix (calibration/information.py).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def _twins():
    """benchmarks/calibration.py as a module (its name is the package's)."""
    spec = importlib.util.spec_from_file_location("calibration_benchmark", HERE / "calibration.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def bin_means(strain: np.ndarray, stress: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean (stress units) of the piecewise-linear curve over each bin [edges[i], edges[i+1]]."""
    grid = np.linspace(edges[0], edges[-1], 4001)
    v = np.interp(grid, strain, stress)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(grid))])
    return np.diff(np.interp(edges, grid, cum)) / np.diff(edges)


def realization(prob, truth, point, errors_pct: list[float], samples: int, radius: float,
                seed: int = 5, workers: int = 2, bins: tuple[int, ...] = (),
                target_curve: tuple[np.ndarray, np.ndarray] | None = None) -> dict:
    """Loss, station RMS misfit (MPa) and station std (MPa) over `samples` latent offsets of
    norm `radius` around the point of `errors_pct`; with `bins`, each run's binned loss
    (squared MPa) against `target_curve` (strain, stress MPa, the origin first)."""
    from calibration.realization import offsets

    dirs = offsets(len(truth), samples, radius, seed)
    z0 = point(prob, truth, errors_pct)
    with ThreadPoolExecutor(workers) as ex:
        runs = list(ex.map(prob.curve, [z0] + [z0 + d for d in dirs]))
    ys = np.array([r[0] for r in runs])
    meas = np.asarray(prob.target.stress)
    loss = [float(np.sum(prob.residuals_of(y) ** 2)) for y in ys]
    binned = {}
    for n in bins:
        te, ts = target_curve
        edges = np.linspace(0.0, min(te[-1], min(r[1][-1] for r in runs)), n + 1)
        tb = bin_means(te, ts, edges)
        binned[str(n)] = [float(np.sum((bin_means(e, s / 1e6, edges) - tb) ** 2))
                          for _, e, s in runs]
    rms = np.sqrt(np.mean((ys - meas) ** 2, axis=1)) / 1e6
    rms_mean = float(np.sqrt(np.mean((ys[1:].mean(axis=0) - meas) ** 2)) / 1e6)
    sd = np.std(ys[1:], axis=0, ddof=1) / 1e6
    post = np.arange(meas.size) > int(np.argmax(meas))
    return {"errors_pct": errors_pct, "radius": radius, "samples": samples,
            "loss": loss[0], "loss_samples": loss[1:], "rms_MPa": float(rms[0]),
            "rms_samples_MPa": rms[1:].tolist(), "rms_of_mean_MPa": rms_mean,
            "station_std_MPa": sd.tolist(),
            "std_pre_peak_MPa": float(np.sqrt(np.mean(sd[~post] ** 2))),
            "std_post_peak_MPa": float(np.sqrt(np.mean(sd[post] ** 2))),
            "std_max_MPa": float(sd.max()), "binned_loss": binned}


def information(prob, truth, point, errors_pct: list[float], samples: int, step: float,
                noise_mpa: float, workers: int = 2, seed: int = 5) -> dict:
    """calibration/information.py's bound at the point of `errors_pct` (latent step `step`),
    three covariance models (the stated noise alone; noise + the realization covariance shrunk
    half-way to its diagonal; its diagonal alone), the chance of landing within 5 % per
    parameter and for the first three together, and the differences against the forward-mode
    Jacobian before the peak."""
    from calibration import information as info
    from calibration.realization import post_peak_std, pre_peak

    z0 = point(prob, truth, errors_pct)
    centre, J = info.sample(prob, z0, samples, step, seed, workers)
    _, Jz = prob.stress_jacobian(z0)
    Jz = np.asarray(Jz) / 1e6
    pre = pre_peak(prob)
    rows = []
    for name, shrink in (("noise only", None), ("noise + realization (shrunk 0.5)", 0.5),
                         ("noise + realization (diagonal)", 1.0)):
        for w in info.summarise(prob, z0, centre, J, noise_mpa, samples, step, shrink):
            if w["window"] == "up to the peak" and shrink is not None:
                continue  # the realization spread before the peak is ~0.002 MPa
            pct = np.array([np.inf if v is None else 100 * v for v in w["rel_std"]])
            rows.append({"window": w["window"], "covariance": name, "stations": w["stations"],
                         "std_pct": [float(v) if np.isfinite(v) else None for v in pct],
                         "p_within_5pct": info.within_probability(pct, 5.0).tolist(),
                         "p_first3_within_5pct": joint_within(
                             pct, np.array(w["correlation"], dtype=float), 5.0, 3),
                         "max_abs_corr": w["max_abs_correlation"]})
    return {"errors_pct": errors_pct, "samples": samples, "step_latent": step,
            "noise_MPa": noise_mpa, "names": [s.name for s in prob.specs],
            "fd_vs_jacfwd_pre_peak": (np.abs(J[pre] - Jz[pre]).max(axis=0)
                                      / np.abs(Jz[pre]).max(axis=0)).tolist(),
            "realization_std_post_peak_MPa": post_peak_std(prob, centre), "bounds": rows}


def joint_within(std: np.ndarray, corr: np.ndarray, tol: float, first: int,
                 draws: int = 200_000, seed: int = 0) -> float:
    """P(|e_i| < tol for each of the `first` parameters), e normal with zero mean, `std` and
    `corr` (seeded Monte Carlo of `draws` samples; 0 where the bound is infinite)."""
    sd = np.asarray(std, np.float64)[:first]
    if not np.isfinite(sd).all():
        return 0.0
    cov = np.asarray(corr, np.float64)[:first, :first] * np.outer(sd, sd)
    e = np.random.default_rng(seed).multivariate_normal(np.zeros(first), cov, draws)
    return float(np.mean(np.all(np.abs(e) < tol, axis=1)))


def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _print_information(scene: str, rows: list[dict]) -> None:
    for r in rows:
        names = [n.split("_MPa")[0] for n in r["names"]]
        print(f"scene {scene}: information bound at {r['errors_pct']} (std %; P(within 5 %)); "
              f"noise {r['noise_MPa']:g} MPa, trend from the mean of {r['samples']} runs at "
              f"+-{r['step_latent']:g} latent, realization std past the peak "
              f"{r['realization_std_post_peak_MPa']:.3f} MPa")
        print("  differences / jacfwd before the peak (max |diff| / max |jacfwd|): "
              + ", ".join(f"{n} {v:.2g}" for n, v in zip(names, r["fd_vs_jacfwd_pre_peak"],
                                                         strict=True)))
        print(f"  {'window':<17}{'covariance':<34}{'st.':>4}"
              + "".join(f"{n:>24}" for n in names) + f"{'P(first 3)':>11}{'max|corr|':>10}")
        for b in r["bounds"]:
            cells = "".join(f"{_fmt(sd, '.3g') + ' %; ' + format(p, '.2f'):>24}" for sd, p in
                            zip(b["std_pct"], b["p_within_5pct"], strict=True))
            print(f"  {b['window']:<17}{b['covariance']:<34}{b['stations']:>4}{cells}"
                  f"{b['p_first3_within_5pct']:>11.3f}{_fmt(b['max_abs_corr'], '.4f'):>10}")


def interval_check(prob, truth, point, errors_pct: list[float]) -> dict:
    """The report's intervals at the point, the interval check's rises, coverage, flags."""
    from calibration import interval_check as check
    from calibration import report

    z = point(prob, truth, errors_pct)
    r, Jz, _, _ = prob.outputs_jacobian(z)
    rep = report.uncertainty(prob.specs, z, r, Jz)
    laplace = list(rep["interval"])
    check.check_intervals(prob, z, rep, r, Jz)
    return {"errors_pct": errors_pct, "names": rep["names"], "truth": list(map(float, truth)),
            "laplace": laplace, "covers": [None if iv is None else bool(iv[0] <= t <= iv[1])
                                           for iv, t in zip(laplace, truth, strict=True)],
            "check": rep["interval_check"], "flags": rep["flags"]}


def _print_realization(scene: str, rows: list[dict]) -> None:
    r0 = rows[0]
    print(f"scene {scene}: {r0['samples']} samples at latent radius {r0['radius']:g} around "
          "each point (loss = the fit's; RMS and std in MPa)")
    print(f"{'point (errors %)':<34}{'loss':>10}{'samples mean':>14}{'min':>10}{'max':>10}"
          f"{'RMS':>8}{'RMS samples':>14}{'RMS mean':>9}{'std pre':>9}{'std post':>9}"
          f"{'std max':>9}")
    for r in rows:
        ls, rs = np.array(r["loss_samples"]), np.array(r["rms_samples_MPa"])
        print(f"{str(r['errors_pct']):<34}{r['loss']:>10.3g}{ls.mean():>14.3g}{ls.min():>10.3g}"
              f"{ls.max():>10.3g}{r['rms_MPa']:>8.3f}{f'{rs.min():.3f}-{rs.max():.3f}':>14}"
              f"{r['rms_of_mean_MPa']:>9.3f}{r['std_pre_peak_MPa']:>9.3f}{r['std_post_peak_MPa']:>9.3f}"
              f"{r['std_max_MPa']:>9.3f}")


def _print_bins(rows: list[dict]) -> None:
    ref = rows[0]
    keys = [("stations", "loss_samples", "loss")] + [
        (f"{n} bins", n, None) for n in ref["binned_loss"]]
    print(f"one run per point: loss at the point; min over its samples / max over those of "
          f"{ref['errors_pct']} (> 1: separated by one run)")
    print(f"{'point (errors %)':<34}" + "".join(f"{k:>24}" for k, _, _ in keys))
    for r in rows:
        cells = []
        for _, key, point_key in keys:
            if point_key:
                at, sm, rs = r[point_key], r[key], ref[key]
            else:
                at, sm, rs = r["binned_loss"][key][0], r["binned_loss"][key][1:], \
                    ref["binned_loss"][key][1:]
            cells.append(f"{at:.3g}; {min(sm) / max(rs):.2f}")
        print(f"{str(r['errors_pct']):<34}" + "".join(f"{c:>24}" for c in cells))


def _print_check(scene: str, rows: list[dict]) -> None:
    print(f"scene {scene}: Laplace intervals at the point and the loss at their ends "
          "(delta chi^2 in the report's scale: actual / quadratic model)")
    for r in rows:
        print(f"point {r['errors_pct']}:")
        for name, t, iv, cov, flags in zip(r["names"], r["truth"], r["laplace"], r["covers"],
                                           r["flags"], strict=True):
            c = r["check"].get(name)
            rises = ("-" if c is None else "  ".join(
                f"{a:.3g} / {m:.3g}" for a, m in zip(c["delta_chi2"], c["delta_chi2_model"],
                                                     strict=True)))
            ivs = "unbounded" if iv is None else f"[{iv[0]:.5g}, {iv[1]:.5g}]"
            print(f"  {name:<22} truth {t:<10.5g} {ivs:<24} covers "
                  f"{'-' if cov is None else ('yes' if cov else 'NO'):<4} {rises:<34} "
                  f"{', '.join(flags) or 'kept'}")


def main(argv: list[str] | None = None) -> int:
    from calibration import information as info
    from calibration import realization

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="issue", help="one scene: tiny or issue")
    ap.add_argument("--work", default="/tmp/rocksph_calibration_benchmark")
    ap.add_argument("--noise-mpa", type=float, default=0.1)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="case override appended to the scene's (repeatable; own work folder)")
    ap.add_argument("--realization", action="append", default=[], metavar="E1,E2,E3,E4")
    ap.add_argument("--interval-check", action="append", default=[], metavar="E1,E2,E3,E4")
    ap.add_argument("--information", action="append", default=[], metavar="E1,E2,E3,E4")
    ap.add_argument("--step", type=float, default=info.DEFAULT_STEP,
                    help="with --information: the latent step of the differences (default "
                         f"{info.DEFAULT_STEP:g}: ~5 %% of a log-scaled parameter)")
    ap.add_argument("--samples", type=int, default=realization.DEFAULT_SAMPLES)
    ap.add_argument("--radius", type=float, default=realization.RADIUS)
    ap.add_argument("--bins", default="", metavar="N,M",
                    help="with --realization: also score each run by its curve's means over N "
                         "strain bins")
    ap.add_argument("--quick", action="store_true", help="tiny scene, the truth, 4 samples")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    scene = "tiny" if args.quick else args.scenes
    if scene not in ("tiny", "issue"):
        ap.error(f"--scenes {scene!r}: allowed tiny or issue (one curve)")
    if args.samples < 2 or not args.radius > 0:
        ap.error("--samples: allowed >= 2; --radius: allowed > 0 (latent units)")
    if not 0 < args.step < 0.5:
        ap.error(f"--step {args.step}: allowed (0, 0.5) latent")
    if args.quick and not (args.realization or args.interval_check or args.information):
        args.realization, args.samples = ["0,0,0,0"], 4
    if not (args.realization or args.interval_check or args.information):
        ap.error("give --realization, --interval-check and / or --information (a point each)")
    import jax

    jax.config.update("jax_enable_x64", True)
    bins, target_curve = _bins(args, ap), None  # bad --bins refused before any run
    tw = _twins()
    args.work = str(tw.use_overrides(Path(args.work), args.set))
    prob, truth = tw._problem(scene, Path(args.work), args.noise_mpa)
    if bins:
        from rocksph_jax.io import read_experimental_curve

        te, ts = read_experimental_curve(tw._target(scene, Path(args.work), args.noise_mpa))
        target_curve = (np.concatenate([[0.0], te]), np.concatenate([[0.0], ts]))
    out = {"scene": scene,
           "realization": [realization(prob, truth, tw._point, tw._errors(t, "--realization"),
                                       args.samples, args.radius, bins=bins,
                                       target_curve=target_curve)
                           for t in args.realization],
           "information": [information(prob, truth, tw._point, tw._errors(t, "--information"),
                                       args.samples, args.step, args.noise_mpa)
                           for t in args.information],
           "interval_check": [interval_check(prob, truth, tw._point,
                                             tw._errors(t, "--interval-check"))
                              for t in args.interval_check]}
    if out["realization"]:
        _print_realization(scene, out["realization"])
        if bins:
            _print_bins(out["realization"])
    if out["interval_check"]:
        _print_check(scene, out["interval_check"])
    if out["information"]:
        _print_information(scene, out["information"])
    if args.json:
        print(json.dumps(out, indent=1))
    return 0


def _bins(args, ap) -> tuple[int, ...]:
    try:
        bins = tuple(int(b) for b in args.bins.split(",") if b.strip())
    except ValueError:
        ap.error(f"--bins {args.bins!r}: allowed a comma list of integers >= 2")
    if any(b < 2 for b in bins) or (bins and not args.realization):
        ap.error(f"--bins {args.bins!r}: allowed integers >= 2, with --realization")
    return bins


if __name__ == "__main__":
    raise SystemExit(main())
