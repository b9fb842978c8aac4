"""Twin recovery of `rocksph calibrate` from its defaults, over random 20-30 % starts.

    python benchmarks/calibration.py [--quick] [--json] [--scenes tiny,issue,joint]
                                     [--starts 8] [--calibrate-args "--method lbfgs ..."]

For each scene the target curve is the solver's own (`rocksph run`, written stress_strain.csv),
then `rocksph calibrate` with its CLI defaults fits cohesion_MPa, softening_threshold,
tensile_strength_MPa and weibull_m from each start (every parameter moved by a random factor
1 +- U(0.2, 0.3), random sign, seeded). Printed per start: the relative error of each parameter,
status, iterations, wall time and whether every reported 3-sigma interval covers the truth
(an 'unbounded' interval covers trivially and is counted apart). The target carries Gaussian
stress noise of --noise-mpa (default 0.1 MPa, seeded), so that the intervals mean something;
the same noise is stated to calibrate (`--noise-mpa`, its misfit test: a fit whose misfit
exceeds the noise reports its intervals unbounded), unless --no-stated-noise.
Scenes:

* tiny: the 126-particle 10 x 20 mm scene of calibration/make_synthetic.py (0.8 % strain);
* issue: the 20 x 40 mm specimen, dx 1 mm, one 6 x 1 mm flaw at 30 deg, 1 m/s, to 1.5 %
  strain (~800 particles, issue 17);
* joint: the tiny scene at two loading rates fitted together (`--joint`): platen 1 m/s (the
  first curve, the reference rate of tensile_strength_MPa, 50 /s) and 0.1 m/s (5 /s), each
  with its own noise (seeds 0 and 1). From one rate m is not determined (only the tensile
  strength at that rate); the rate dependence of the strength separates it, so this scene's
  summary counts m too. `--fit tensile_strength_MPa,weibull_m` fits the tensile pair alone
  (cohesion and softening threshold held at the truth):

    python benchmarks/calibration.py --scenes joint --fit tensile_strength_MPa,weibull_m
        --calibrate-args "--search 15 --window auto"          (one command line)

* issue-joint: the issue scene at 1 m/s and at 0.1 m/s (25,760 steps; one forward run ~20 s
  in float64 on 2 cores) fitted together, the same way.

--set KEY=VALUE (repeatable): a case override appended to every scene's own (targets and fits
alike), for instance `--set model.damage_length_mm=1.84`; such runs keep their targets and fits
in a subfolder of --work named after the overrides.

--quick: the tiny scene, 3 starts. Wall times depend on the machine's load: quote them with it.
Other settings of calibrate through --calibrate-args, e.g. the global first stage:
`--calibrate-args "--search 20 --search-population 16"` (docs/calibration.md).

    python benchmarks/calibration.py --scenes tiny --line-scan=-5.53,38.1,1.59,-63.1

--line-scan E1,E2,E3,E4 (repeatable): instead of fits, the loss (sum of squared station residuals
of the noisy target, the fit's loss) along the straight latent segment from the truth (a = 0) to
the point with those relative errors (%) of the four parameters (a = 1), 29 points from -0.2 to
1.2, and the highest loss between them (a barrier above both ends: the minima are separate).

    python benchmarks/calibration.py --scenes issue --jacobian-check=22,-24,24,-26

--jacobian-check E1,E2,E3,E4: instead of fits, the station Jacobian of the curve at the point
with those relative errors (%), forward mode against central differences of latent step 1e-2
and 1e-3, station by station: where the two differ, the derivative is no guide to a fit step.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

NAMES = ("cohesion_MPa", "softening_threshold", "tensile_strength_MPa", "weibull_m")
ISSUE_SETS = (
    "specimen.width_mm=20", "specimen.height_mm=40", "specimen.dx_mm=1.0",
    "flaws.0.length_mm=6", "flaws.0.width_mm=1", "flaws.0.angle_deg=30",
    "flaws.0.centre_mm=[10.0,20.0]", "loading.platen_speed_m_s=1.0",
    "loading.final_strain=0.015", 'numerics.dtype="float64"', "model.sharpness=30",
)


# --set overrides appended to every scene's sets (benchmarks/calibration.py and twin_points.py)
SCENE_EXTRA: tuple[str, ...] = ()

# scene -> the overrides of each further curve of a joint fit (after the scene's own sets)
JOINT_PARTS: dict[str, tuple[tuple[str, ...], ...]] = {
    "joint": (("loading.platen_speed_m_s=0.1",),),
    "issue-joint": (("loading.platen_speed_m_s=0.1",),),
}


def scene_sets(name: str) -> tuple[str, ...]:
    from calibration import make_synthetic

    if name == "joint":
        return (*make_synthetic.TINY_SETS, "loading.platen_speed_m_s=1.0", *SCENE_EXTRA)
    if name not in ("tiny", "issue", "issue-joint"):
        raise SystemExit(f"--scenes {name!r}: allowed tiny, issue, joint, issue-joint")
    return (*(make_synthetic.TINY_SETS if name == "tiny" else ISSUE_SETS), *SCENE_EXTRA)


def use_overrides(work: Path, sets: list[str]) -> Path:
    """Append `sets` to every scene's (module state, set once per command) and return the work
    folder of such runs: a subfolder named after the overrides, so that their targets are
    never mixed with those of the plain scenes."""
    global SCENE_EXTRA
    SCENE_EXTRA = tuple(sets)
    if not sets:
        return work
    import hashlib

    return work / ("set-" + hashlib.sha1("\n".join(sets).encode()).hexdigest()[:10])


def random_factors(n_starts: int, seed: int = 17) -> np.ndarray:
    """(n_starts, 4) start factors 1 +- U(0.2, 0.3), random signs (seeded)."""
    rng = np.random.default_rng(seed)
    size = rng.uniform(0.2, 0.3, (n_starts, len(NAMES)))
    return 1.0 + np.where(rng.random((n_starts, len(NAMES))) < 0.5, -1.0, 1.0) * size


def _sets_argv(sets) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


def noisy_curve(clean: Path, out: Path, noise_mpa: float, seed: int = 0) -> Path:
    """The run's curve with Gaussian stress noise (MPa, seeded, clipped at 0) as a 2-column
    CSV; noise 0 keeps the run's own file."""
    if noise_mpa <= 0:
        return clean
    from rocksph_jax.io import read_experimental_curve

    e, s = read_experimental_curve(clean)
    s = np.maximum(s + noise_mpa * np.random.default_rng(seed).standard_normal(s.shape), 0.0)
    out.write_text("axial_strain,axial_stress_MPa\n" + "".join(
        f"{a!r},{b!r}\n" for a, b in zip(e.tolist(), s.tolist(), strict=True)))
    return out


def _target(scene: str, work: Path, noise_mpa: float, part: int = 0) -> Path:
    """The noisy target curve of the scene's curve `part` (0: the first; k: joint part k; the
    run made once per work folder, then the noise, seed = part)."""
    from calibration import make_synthetic
    from rocksph_jax import cli as rocksph_cli

    sets = (*scene_sets(scene), *(JOINT_PARTS[scene][part - 1] if part else ()))
    name = f"_{part}" if part else ""
    target = work / scene / f"target{name}"
    if not (target / "stress_strain.csv").exists():
        rocksph_cli.main(["run", str(make_synthetic.EXAMPLE), *_sets_argv(sets),
                          "--out", str(target), "--quiet", "--no-figures", "--snapshots", "2"])
    return noisy_curve(target / "stress_strain.csv", work / scene / f"noisy{name}.csv",
                       noise_mpa, seed=part)


def _joint_argv(scene: str, work: Path, noise_mpa: float) -> list[str]:
    """`--joint` options of the scene's further curves (none for a one-curve scene)."""
    from calibration import make_synthetic

    out = []
    for k, extra in enumerate(JOINT_PARTS.get(scene, ()), start=1):
        curve = _target(scene, work, noise_mpa, k)
        out += ["--joint", ";".join([str(make_synthetic.EXAMPLE), str(curve), *extra])]
    return out


def run_scene(scene: str, n_starts: int, work: Path, extra: list[str],
              noise_mpa: float = 0.0, stated_noise: bool = True,
              names: tuple[str, ...] = NAMES, only: list[int] | None = None) -> list[dict]:
    """One fit of `names` per start (the other parameters stay at the truth, the case's);
    `only`: just these starts of the n_starts drawn."""
    from calibration import make_synthetic
    from rocksph_jax import cli as rocksph_cli

    sets = scene_sets(scene)
    target = work / scene / "target"
    curve = _target(scene, work, noise_mpa)
    joint = _joint_argv(scene, work, noise_mpa)
    rows = []
    truth = None
    for i, f in enumerate(random_factors(n_starts)):
        if only is not None and i not in only:
            continue
        out = work / scene / f"start{i}"
        if truth is None:  # the truth in the fit's parameters: a zero-iteration fit
            probe = work / scene / "truth"
            rocksph_cli.main(["calibrate", str(make_synthetic.EXAMPLE), "--curve",
                              str(target / "stress_strain.csv"), "--fit", ",".join(NAMES),
                              "--iterations", "0", "--screen", "1", "--search", "0",
                              "--no-figures", "--out", str(probe), *_sets_argv(sets)])
            truth = json.loads((probe / "fit.json").read_text())["start"]
        starts = [a for n, fi in zip(NAMES, f, strict=True) if n in names
                  for a in ("--start", f"{n}={float(truth[n] * fi)!r}")]
        stated = ["--noise-mpa", repr(noise_mpa)] if noise_mpa > 0 and stated_noise else []
        t0 = time.perf_counter()
        rocksph_cli.main(["calibrate", str(make_synthetic.EXAMPLE), "--curve", str(curve),
                          "--fit", ",".join(names), *starts, *stated, *joint,
                          "--no-figures", "--out", str(out), *_sets_argv(sets), *extra])
        wall = time.perf_counter() - t0
        res = json.loads((out / "fit.json").read_text())
        err = {n: res["parameters"][n] / truth[n] - 1.0 for n in names}
        iv = res["interval_3sigma"]
        cover = [iv[n] is None or iv[n][0] <= truth[n] <= iv[n][1] for n in names]
        rows.append({"scene": scene, "start": i, "factors": f.tolist(), "rel_error": err,
                     "status": res["status"], "iterations": res["iterations"],
                     "wall_s": wall, "covered": all(cover),
                     "unbounded": [n for n in names if iv[n] is None],
                     "misfit_flagged": res["report"].get("misfit", {}).get("consistent") is False,
                     "particles": res["run"]["particles"], "n_steps": res["run"]["n_steps"]})
        print(_row(rows[-1]), flush=True)
    return rows


def line_scan(scene: str, work: Path, noise_mpa: float, errors_pct: list[float],
              points: int = 29) -> list[tuple[float, float]]:
    """(a, loss) along the latent segment truth (a = 0) -> truth x (1 + errors_pct / 100)."""
    prob, truth = _problem(scene, work, noise_mpa)
    z_true, z_far = prob.latent(truth), _point(prob, truth, errors_pct)
    return [(float(a), float(np.sum(prob.residuals(z_true + a * (z_far - z_true)) ** 2)))
            for a in np.linspace(-0.2, 1.2, points)]


def _problem(scene: str, work: Path, noise_mpa: float):
    """The fit problem of the scene's noisy target, and the truth in its parameters."""
    from calibration import make_synthetic, parts, transforms

    curve = _target(scene, work, noise_mpa)
    specs = transforms.specs(list(NAMES))
    part, _ = parts.share_tensile_rate(
        parts.build_part(make_synthetic.EXAMPLE, curve, list(scene_sets(scene)), specs), specs)
    # the case's values are the truth; in the fit's parameters (tensile strength at the rate)
    return part.problem, transforms.params_value(part.problem.params, part.problem.specs,
                                                 part.setup.model)


def _point(prob, truth, errors_pct: list[float]) -> np.ndarray:
    """Latent z of truth x (1 + errors_pct / 100)."""
    return prob.latent([v * (1 + e / 100) for v, e in zip(truth, errors_pct, strict=True)])


def jacobian_check(scene: str, work: Path, noise_mpa: float, errors_pct: list[float],
                   steps: tuple[float, ...] = (1e-2, 1e-3)) -> dict:
    """Station stress (MPa), forward-mode d stress / d z (MPa per latent unit) and central
    differences of each latent step, at truth x (1 + errors_pct / 100)."""
    prob, truth = _problem(scene, work, noise_mpa)
    z = _point(prob, truth, errors_pct)
    y, J = prob.stress_jacobian(z)
    out = {"errors_pct": errors_pct, "strain": prob.stations.strain.tolist(),
           "stress_MPa": (np.asarray(y) / 1e6).tolist(), "jacfwd": (np.asarray(J) / 1e6).tolist()}
    for h in steps:
        fd = np.stack([(prob.stress(z + h * e) - prob.stress(z - h * e)) / (2e6 * h)
                       for e in np.eye(len(z))], axis=1)
        out[f"fd_{h:g}"] = fd.tolist()
    return out


def _print_jacobian_check(res: dict) -> None:
    J = np.array(res["jacfwd"])
    fds = {k[3:]: np.array(v) for k, v in res.items() if k.startswith("fd_")}
    print(f"station Jacobian at errors {res['errors_pct']} %: |dS/dz| (MPa per latent unit) "
          "and |jacfwd - FD| / |FD| per station")
    print("strain %  stress MPa  |jacfwd|  " + "  ".join(f"|FD {h}|  diff {h}" for h in fds))
    for i, e in enumerate(res["strain"]):
        cols = "  ".join(f"{np.linalg.norm(fd[i]):>8.3g}  {_rel(J[i], fd[i]):>8.3g}"
                         for fd in fds.values())
        print(f"{100 * e:8.3f}  {res['stress_MPa'][i]:10.2f}  {np.linalg.norm(J[i]):8.3g}  "
              + cols)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    n = np.linalg.norm(b)
    return float(np.linalg.norm(a - b) / n) if n > 0 else float(np.linalg.norm(a) > 0)


def _row(r: dict) -> str:
    e = "  ".join(f"{100 * r['rel_error'][n]:+7.2f}" if n in r["rel_error"] else f"{'-':>7}"
                  for n in NAMES)
    return (f"{r['scene']:<6}{r['start']:>3}  {e}  {r['status']:<16}{r['iterations']:>4}"
            f"{r['wall_s']:>9.0f}  {'yes' if r['covered'] else 'NO':<4}"
            f"{','.join(u[:8] for u in r['unbounded']) or '-'}"
            f"{'  (misfit > noise)' if r.get('misfit_flagged') else ''}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny scene, 3 starts")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON at the end")
    ap.add_argument("--scenes", default="tiny,issue")
    ap.add_argument("--starts", type=int, default=8)
    ap.add_argument("--only", default=None, metavar="I,J,...",
                    help="fit only these starts of the --starts drawn (the draws depend on "
                         "--starts)")
    ap.add_argument("--work", default="/tmp/rocksph_calibration_benchmark")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="case override appended to every scene (repeatable; own work folder)")
    ap.add_argument("--noise-mpa", type=float, default=0.1,
                    help="Gaussian stress noise of the target (MPa; 0: the noise-free twin, "
                         "whose intervals are ~0 wide)")
    ap.add_argument("--no-stated-noise", action="store_true",
                    help="do not pass the target's noise to calibrate as --noise-mpa (the "
                         "misfit test; by default it is passed, as a lab states its noise)")
    ap.add_argument("--fit", default=",".join(NAMES),
                    help="the fitted parameters, a subset of " + ", ".join(NAMES) + " (the "
                         "others stay at the truth)")
    ap.add_argument("--calibrate-args", default="",
                    help="extra `rocksph calibrate` options (default: none, the CLI defaults)")
    ap.add_argument("--line-scan", action="append", default=[], metavar="E1,E2,E3,E4",
                    help="loss along the segment from the truth to these relative errors (%%) "
                         "of " + ", ".join(NAMES) + " (no fits)")
    ap.add_argument("--jacobian-check", default=None, metavar="E1,E2,E3,E4",
                    help="station Jacobian (forward mode) against central differences at the "
                         "point of these relative errors (%%) (no fits)")
    args = ap.parse_args(argv)
    scenes = ["tiny"] if args.quick else args.scenes.split(",")
    fit = tuple(n for n in NAMES if n in args.fit.split(","))
    if not fit or len(fit) != len(args.fit.split(",")):
        ap.error(f"--fit {args.fit!r}: allowed a comma list of {', '.join(NAMES)}")
    import jax

    jax.config.update("jax_enable_x64", True)  # every scene is float64
    args.work = str(use_overrides(Path(args.work), args.set))
    if args.set:
        print(f"scene overrides {' '.join(args.set)}: work folder {args.work}")
    if (args.jacobian_check or args.line_scan) and scenes[0] in JOINT_PARTS:
        ap.error(f"--scenes {scenes[0]}: --line-scan and --jacobian-check take a one-curve "
                 "scene (tiny or issue)")
    if args.jacobian_check:
        res = jacobian_check(scenes[0], Path(args.work), args.noise_mpa,
                             _errors(args.jacobian_check, "--jacobian-check"))
        if args.json:
            print(json.dumps(res, indent=1))
        else:
            _print_jacobian_check(res)
        return 0
    if args.line_scan:
        return _print_scans(scenes[0], Path(args.work), args.noise_mpa, args.line_scan,
                            args.json)
    n = 3 if args.quick else args.starts
    only = None if args.only is None else [int(v) for v in args.only.split(",")]
    if only is not None and not all(0 <= i < n for i in only):
        ap.error(f"--only {args.only!r}: allowed start indices 0 to {n - 1}")
    print("scene start  " + "  ".join(f"{n[:7]:>7}" for n in NAMES)
          + "  (error %)  status        iters  wall_s  3-sigma covers / unbounded")
    rows = []
    for s in scenes:
        rows += run_scene(s, n, Path(args.work), args.calibrate_args.split(), args.noise_mpa,
                          not args.no_stated_noise, fit, only)
    for s in scenes:
        sub = [r for r in rows if r["scene"] == s]
        # m counts only where two rates see it
        names = [k for k in (NAMES if s in JOINT_PARTS else NAMES[:3]) if k in fit]
        ok = sum(all(abs(r["rel_error"][k]) < 0.05 for k in names) for r in sub)
        print(f"{s}: {', '.join(names)} within 5 % in {ok} of "
              f"{len(sub)} starts; intervals cover the truth in "
              f"{sum(r['covered'] for r in sub)} of {len(sub)}")
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0


def _errors(text: str, option: str) -> list[float]:
    errs = [float(v) for v in text.split(",")]
    if len(errs) != len(NAMES):
        raise SystemExit(f"{option} {text!r}: give {len(NAMES)} errors (%), one each for "
                         f"{', '.join(NAMES)}")
    return errs


def _print_scans(scene: str, work: Path, noise_mpa: float, texts: list[str],
                 as_json: bool) -> int:
    out = []
    for text in texts:
        errs = _errors(text, "--line-scan")
        scan = line_scan(scene, work, noise_mpa, errs)
        a, loss = np.array(scan).T
        inner = (a > 0) & (a < 1)
        out.append({"errors_pct": errs, "scan": scan,
                    "loss_truth": float(loss[np.isclose(a, 0)][0]),
                    "loss_end": float(loss[np.isclose(a, 1)][0]),
                    "barrier": float(np.max(loss[inner]))})
    if as_json:
        print(json.dumps(out, indent=1))
        return 0
    print(f"scene {scene}: loss along truth (a = 0) -> the point of the given errors (a = 1)")
    print("a      " + "  ".join(f"{r['errors_pct']}"[:26].ljust(26) for r in out))
    for k, a in enumerate(np.array(out[0]["scan"])[:, 0]):
        print(f"{a:+.2f}  " + "  ".join(f"{r['scan'][k][1]:<26.4e}" for r in out))
    for r in out:
        separate = r["barrier"] > max(r["loss_truth"], r["loss_end"])
        print(f"{r['errors_pct']}: loss {r['loss_truth']:.4e} at the truth, {r['loss_end']:.4e} "
              f"at the end, highest between {r['barrier']:.4e} "
              f"({'a barrier: separate minima' if separate else 'no barrier'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
