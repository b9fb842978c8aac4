"""Multi-fidelity calibration recipe: fit on a coarse lattice, then refine on the fine one.

    python benchmarks/multifidelity.py [--json] [--no-direct]

Scene: the tiny 45 deg twin of calibration/make_synthetic.py (10 x 20 mm, platen 2 m/s,
float64, smooth switches of sharpness 30). The "measured" curve is the solver's own at the
project defaults (make_synthetic.TRUTH) on the FINE lattice (dx 0.625 mm, ~500 particles), so the
right answer is known. The fits use Levenberg-Marquardt on the jacfwd curve Jacobian, by default
two parameters (cohesion, log10 k; the others at their true values), start 30 % off:

1. coarse: dx 1.25 mm (~126 particles) fitted to the fine curve from the start;
2. refine: dx 0.625 mm fitted from the coarse result (a few iterations);
3. direct (reference, skip with --no-direct): dx 0.625 mm fitted from the start.

Printed per stage: particles, iterations, wall time (compiles included: what a user waits),
the fitted parameters, their error against the truth and the optimiser's message. The coarse
stage finds the parameters of the coarse model that best mimic the fine curve (a resolution
bias); the refinement starts in the right basin and removes the bias. About 2 min on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FINE_DX_MM = 0.625
# 30 % off, with the signs of the twin test (tests/test_calibration_fit.py)
START_FACTOR = {"cohesion_MPa": 0.7, "softening_threshold": 1.3, "weibull_log10_k": 0.7,
                "weibull_m": 0.7}
# By default cohesion and log10 k are fitted, the softening threshold and m held at their true
# values: log10 k and m are identified only as a combination (correlation +1.000), and the
# softening threshold is resolution dependent (softening localises in a band ~2h wide), so it
# does not transfer from the coarse lattice (docs/speed_accuracy.md has the 3- and 4-parameter
# outcomes: `--fit` with them shows it)
DEFAULT_FIT = "cohesion_MPa,weibull_log10_k"
N_STATIONS = 36


def _problem(dx_mm: float, names: list[str], target_strain: np.ndarray | None,
             target_stress: np.ndarray | None):
    from calibration import curves, fit, losses, make_synthetic, transforms
    from rocksph_jax.sph import integrate

    s = make_synthetic.tiny_setup(f"specimen.dx_mm={dx_mm}")
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    rec = curves.record_strains(s.model, s.params, s.n_steps)
    if target_strain is None:  # the fine run makes the "measured" curve
        strain = curves.station_grid(rec[-1] / N_STATIONS, rec[-1], N_STATIONS)
        stations = curves.make_stations(strain, rec)
        target_stress = np.asarray(fit.sampled_curve(s.model, s.params, st, s.n_steps, stations))
        target_strain = stations.strain
    stations = curves.make_stations(target_strain, rec)
    target = losses.make_target(stations.strain, target_stress)
    specs = transforms.specs(names)
    problem = fit.Problem(s.model, s.params, st, s.n_steps, specs, stations, target)
    return problem, s.particles.n, target_strain, target_stress


def _stage(name: str, problem, n: int, x0: np.ndarray, iterations: int, truth: np.ndarray):
    from calibration import fit

    t0 = time.perf_counter()
    res = fit.fit(problem, problem.latent(x0), method="lm", iterations=iterations)
    wall = time.perf_counter() - t0
    err = res.values / truth - 1.0
    return {"stage": name, "n_particles": int(n), "iterations": int(res.iterations),
            "wall_s": round(wall, 1), "loss": float(res.loss), "converged": bool(res.converged),
            "message": res.message,
            "parameters": res.values.tolist(), "rel_error": err.tolist(),
            "max_abs_rel_error": float(np.max(np.abs(err)))}, res.values


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print one JSON list of rows")
    ap.add_argument("--no-direct", action="store_true", help="skip the direct fine fit")
    ap.add_argument("--coarse-iterations", type=int, default=25)
    ap.add_argument("--refine-iterations", type=int, default=6)
    ap.add_argument("--fit", default=DEFAULT_FIT, help=f"parameters to fit ({DEFAULT_FIT})")
    args = ap.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    from calibration import make_synthetic

    names = [n.strip() for n in args.fit.split(",") if n.strip()]
    unknown = sorted(set(names) - set(make_synthetic.TRUTH))
    if unknown:
        raise SystemExit(f"--fit {unknown}: allowed {list(make_synthetic.TRUTH)}")
    truth = np.array([make_synthetic.TRUTH[n] for n in names])
    fine, n_fine, e_t, s_t = _problem(FINE_DX_MM, names, None, None)
    coarse, n_coarse, _, _ = _problem(1.25, names, e_t, s_t)
    start = truth * np.array([START_FACTOR[n] for n in names])
    rows = []
    row, x_coarse = _stage("coarse", coarse, n_coarse, start, args.coarse_iterations, truth)
    rows.append(row)
    row, _ = _stage("refine", fine, n_fine, x_coarse, args.refine_iterations, truth)
    rows.append(row)
    if not args.no_direct:
        rows.append(_stage("direct", fine, n_fine, start, args.coarse_iterations, truth)[0])
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"truth (fine dx {FINE_DX_MM} mm): " +
          ", ".join(f"{k} = {v:g}" for k, v in zip(names, truth, strict=True)) +
          f"; start = truth x {[START_FACTOR[n] for n in names]}; other parameters at the truth; "
          f"device {jax.devices()[0].device_kind}")
    print(f"{'stage':8} {'N':>5} {'iter':>5} {'wall s':>8} {'loss':>10} " +
          " ".join(f"{n[:14]:>14}" for n in names) + "  max |err|")
    for r in rows:
        vals = " ".join(f"{v:8.4g} {e:+5.1%}" for v, e in zip(r["parameters"], r["rel_error"],
                                                                strict=True))
        print(f"{r['stage']:8} {r['n_particles']:5d} {r['iterations']:5d} {r['wall_s']:8.1f} "
              f"{r['loss']:10.3e} {vals}  {r['max_abs_rel_error']:.2%}  ({r['message']})")
    total = rows[0]["wall_s"] + rows[1]["wall_s"]
    print(f"coarse + refine: {total:.0f} s" +
          (f"; direct fine fit: {rows[2]['wall_s']:.0f} s" if len(rows) > 2 else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
