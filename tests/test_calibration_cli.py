"""`rocksph calibrate` in-process on the tiny scene with the shipped SYNTHETIC curve (2 Adam
iterations): fit.json keys, figures, and one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from calibration import cheng2018, cli, make_synthetic, yang2022
from rocksph_jax import io
from rocksph_jax.case import config

DATA = Path(__file__).resolve().parents[1] / "calibration" / "data"
CURVE = DATA / "synthetic_45deg_curve.csv"
PNG = b"\x89PNG\r\n\x1a\n"


# the tests below exercise one piece each on a fit from the given start: no global search, the
# jacfwd Jacobian, no scan after a fit short of the noise (an `extra` --search / --mode /
# --scan after these overrides them)
PIECE = ("--search", "0", "--mode", "forward", "--scan", "0")


def _argv(out: Path, *extra: str, fit: str = ",".join(make_synthetic.TRUTH)) -> list[str]:
    sets = [a for s in make_synthetic.TINY_SETS for a in ("--set", s)]
    return [str(make_synthetic.EXAMPLE), "--curve", str(CURVE), "--fit", fit,
            "--stations", "36", "--out", str(out), *sets, *PIECE, *extra]


def test_defaults_search_first_then_lm_on_forward_differences(capsys):
    """Without options a fit is the global search (35 generations of 16, float32 runs) and LM on
    forward differences, twice (--multi-start 2), on the auto window, up to
    SEARCH_MAX_PARTICLE_STEPS per forward run; up to SHORT_SEARCH_MAX_PARTICLE_STEPS a short
    search (8 generations of 8) and one fit; a larger run fits once
    from the screened starts and says so, unless a search option asks for it; with --ensemble
    (N runs per evaluation) no search and jacfwd; every option given is kept, and the explicit
    command line names the resolved values."""
    from calibration import options

    small, large = 126 * 360, options.SEARCH_MAX_PARTICLE_STEPS + 1
    bare = _argv(Path("x"))[:-len(PIECE)]

    def resolved(argv, particle_steps=small):
        args = cli.parse_args(argv)
        options.check_args(args)
        options.resolve_search(args, particle_steps)
        return args

    args = resolved(bare)
    assert (args.search, args.search_population, args.search_dtype, args.mode) == (
        options.DEFAULT_SEARCH, options.DEFAULT_SEARCH_POPULATION, "float32", "fd")
    assert (options.DEFAULT_SEARCH, options.DEFAULT_SEARCH_POPULATION) == (35, 16)
    # a second search and fit (the lower loss kept); the stations end after the main drop
    assert (args.multi_start, args.window, args.post_drop) == (2, "auto", None)
    assert (options.DEFAULT_MULTI_START, options.DEFAULT_POST_DROP) == (2, 0.75)
    cmd = options.command_line(args)
    for opt, val in (("--search", "35"), ("--search-population", "16"),
                     ("--search-dtype", "float32"), ("--mode", "fd"), ("--multi-start", "2"),
                     ("--window", "auto")):
        assert cmd[cmd.index(opt) + 1] == val
    capsys.readouterr()
    mid = resolved(bare, large)  # a short search and one fit (the joint two-rate twin's size)
    assert (mid.search, mid.search_population, mid.search_dtype, mid.multi_start) == (
        8, 8, "float32", 1)
    assert options.SHORT_SEARCH == (8, 8) and "a short search: one forward run is 5e+06" in (
        capsys.readouterr().out)
    assert resolved(bare, options.SHORT_SEARCH_MAX_PARTICLE_STEPS).search == 8
    capsys.readouterr()
    big = resolved(bare, options.SHORT_SEARCH_MAX_PARTICLE_STEPS + 1)
    assert (big.search, big.search_population, big.search_dtype, big.mode, big.multi_start) == (
        0, None, "case", "fd", 1)
    assert "no search: one forward run is" in capsys.readouterr().out
    assert big.scan == 25  # the scan after a fit short of the stated noise (--noise-mpa only)
    asked = resolved([*bare, "--search-population", "8"], large)
    assert (asked.search, asked.search_population, asked.search_dtype) == (35, 8, "float32")
    ens = resolved([*bare, "--ensemble", "2"])
    assert (ens.search, ens.search_population, ens.search_dtype, ens.mode, ens.multi_start) == (
        0, None, "case", "forward", 1)
    given = resolved(_argv(Path("x"), "--search", "3", "--search-population", "6",
                           "--search-dtype", "case", "--mode", "reverse"), large)
    assert (given.search, given.search_population, given.search_dtype, given.mode) == (
        3, 6, "case", "reverse")
    none = resolved(_argv(Path("x")))
    assert (none.search, none.search_population, none.search_dtype) == (0, None, "case")


def test_synthetic_curve_is_labelled_synthetic():
    head = [ln for ln in CURVE.read_text().splitlines() if ln.startswith("#")]
    text = "\n".join(head).lower()
    assert "synthetic" in head[0].lower() and "not experimental" in text
    for word in ("parameters", "noise", "command", "cohesion_mpa"):
        assert word in text


def test_calibrate_writes_fit_json_and_figures(tmp_path, capsys):
    out = tmp_path / "fit"
    args = cli.parse_args(_argv(out, "--iterations", "2", "--method", "adam", "--screen", "1",
                                "--start", "cohesion_MPa=13.5",
                                "--start", "weibull_m=8.5", "--weight", "residual=0.3"))
    assert cli.main_calibrate(args) == 0
    res = json.loads((out / "fit.json").read_text())
    assert res["loss_weights"]["residual"] == pytest.approx(0.3)
    assert res["loss_weights"]["energy"] == 0.0 and "residual_error" in res["loss_terms"]
    for key in ("parameters", "loss_history", "converged", "start", "units", "iterations",
                "laplace_std", "correlation", "sensitivity", "loss_terms", "stations"):
        assert key in res, key
    assert list(res["parameters"]) == list(make_synthetic.TRUTH)
    assert res["start"]["cohesion_MPa"] == pytest.approx(13.5)
    assert res["start"]["weibull_m"] == pytest.approx(8.5)
    assert res["units"]["cohesion_MPa"] == "MPa"
    assert isinstance(res["converged"], bool) and res["iterations"] == 2
    assert len(res["loss_history"]) == 3 and res["loss_history"][-1] < res["loss_history"][0]
    assert len(res["correlation"]) == 4 and len(res["stations"]["strain"]) == 36
    for name in ("fit_curve.png", "loss_history.png", "parameter_traces.png", "sensitivity.png"):
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 2000, name
    assert (out / "fit_state.json").exists()
    assert "iteration 2" in capsys.readouterr().out


def test_calibrate_errors_name_the_option(tmp_path):
    with pytest.raises(ValueError, match="weibull_q"):
        cli.main_calibrate(cli.parse_args(_argv(tmp_path, fit="cohesion_MPa,weibull_q")))
    with pytest.raises(ValueError, match="--iterations"):
        cli.main_calibrate(cli.parse_args(_argv(tmp_path, "--iterations", "-1")))
    with pytest.raises(ValueError, match="not among the fitted"):
        cli.main_calibrate(cli.parse_args(_argv(tmp_path, "--start", "friction_angle_deg=40")))
    with pytest.raises(ValueError, match="--weight 'energie=1'.*drop_strain"):
        cli.main_calibrate(cli.parse_args(_argv(tmp_path, "--weight", "energie=1")))
    with pytest.raises(ValueError, match="loss weight energy = -1.0 is out of range"):
        cli.main_calibrate(cli.parse_args(_argv(tmp_path, "--weight", "energy=-1")))


def test_experiment_cases_build():
    """The Yang and (assumed) Cheng specimens are valid cases: geometry, ranges, flaw."""
    yang = config.build(config.resolve_case(yang2022.case(dx_mm=2.0)))
    assert yang.specimen.width_m == pytest.approx(0.05) and len(yang.specimen.flaws) == 1
    assert yang.params.cohesion_pa == pytest.approx(15e6)
    assert 1000 < yang.particles.n < 1300
    cheng = config.resolve_case(cheng2018.case(angle_deg=30.0))
    assert "ASSUMED" in cheng["meta"]["description"]
    assert cheng["flaws"][0]["angle_deg"] == 30.0


def test_run_curve_round_trips_through_calibrate(tmp_path, capsys):
    """`rocksph run` writes stress_strain.csv (8 named columns); `rocksph calibrate --curve` on
    it must accept it and, fitted from the case's own values, stay at zero loss."""
    from rocksph_jax import cli as rocksph_cli

    sets = [a for s in make_synthetic.TINY_SETS for a in ("--set", s)]
    run_dir = tmp_path / "run"
    assert rocksph_cli.main(["run", str(make_synthetic.EXAMPLE), *sets, "--out", str(run_dir),
                             "--quiet", "--no-figures", "--snapshots", "2"]) == 0
    curve = run_dir / "stress_strain.csv"
    assert len(curve.read_text().splitlines()[-1].split(",")) == len(io.CURVE_COLUMNS)
    out = tmp_path / "fit"
    assert rocksph_cli.main(["calibrate", str(make_synthetic.EXAMPLE), "--curve", str(curve),
                             "--fit", "cohesion_MPa", "--iterations", "1", "--no-figures",
                             "--out", str(out), *sets, *PIECE]) == 0
    res = json.loads((out / "fit.json").read_text())
    assert res["parameters"]["cohesion_MPa"] == pytest.approx(15.0, rel=1e-3)
    assert res["loss_terms"]["nrmse"] < 1e-3
    # provenance: command line, every --set, resolved case, versions
    cmd = res["command_line"]
    assert cmd[:3] == ["rocksph", "calibrate", str(make_synthetic.EXAMPLE)]
    assert cmd[cmd.index("--fit") + 1] == "cohesion_MPa" and "--no-figures" in cmd
    assert res["sets"] == list(make_synthetic.TINY_SETS)
    assert res["resolved_case"]["specimen"]["dx_mm"] == 1.25
    assert {"jax", "numpy", "optax", "rocksph_jax", "python"} <= set(res["versions"])
    text = capsys.readouterr().out
    assert "reduced chi^2" in text and "3-sigma interval" in text and "at bound" in text
    assert (out / "report.txt").read_text().startswith("parameter")
    # the fitted case reproduces the fitted curve under `rocksph run`
    again = tmp_path / "again"
    assert rocksph_cli.main(["run", str(out / "fitted_case.toml"), "--out", str(again),
                             "--quiet", "--no-figures", "--snapshots", "2"]) == 0
    e, s = io.read_experimental_curve(again / "stress_strain.csv")
    st = res["stations"]
    peak = max(st["measured_stress_MPa"])
    np.testing.assert_allclose(np.interp(st["strain"], e, s), st["fitted_stress_MPa"],
                               atol=1e-3 * peak)


def test_profile_of_the_worst_parameter_in_fit_json(tmp_path, capsys, monkeypatch):
    """`--profile 1` after a short 2-parameter fit on the tiny scene (2 one-iteration refits:
    the wiring; the profile's numbers are tested in test_calibration_profile.py): written to
    fit.json and report.txt, pinned at +-2.5 % latent of the fitted value. Also: fitted values
    that make an invalid case (a derived log10 k of 255) still leave fit.json, with a
    warning and no fitted_case.toml."""
    from calibration import report

    fitted_case = report.fitted_case

    def beyond_range(*args):
        case = fitted_case(*args)
        case["material"]["weibull_log10_k"] = 255.2
        return case

    monkeypatch.setattr(report, "fitted_case", beyond_range)
    out = tmp_path / "fit"
    args = cli.parse_args(_argv(out, "--iterations", "1", "--screen", "1", "--profile", "1",
                                "--no-figures", fit="cohesion_MPa,weibull_m"))
    assert cli.main_calibrate(args) == 0
    res = json.loads((out / "fit.json").read_text())
    prof = res["profile"]
    assert prof["name"] in ("cohesion_MPa", "weibull_m") and len(prof["rows"]) == 2
    assert prof["best"] == pytest.approx(res["parameters"][prof["name"]])
    assert [r["offset"] for r in prof["rows"]] == [-0.025, 0.025]
    lo, hi = prof["interval"]
    assert (lo is None or lo < prof["best"]) and (hi is None or hi > prof["best"])
    assert f"profile of {prof['name']}" in (out / "report.txt").read_text()
    printed = capsys.readouterr().out
    assert "profile interval" in printed
    assert res["curves"][0]["fitted_case_toml"] is None and not (out / "fitted_case.toml").exists()
    assert any("weibull_log10_k" in w and "not written" in w for w in res["warnings"])
    assert "warning: the fitted parameters make an invalid case" in printed
    with pytest.raises(ValueError, match="--profile = 6 is out of range"):
        cli.main_calibrate(cli.parse_args(_argv(out, "--profile", "6")))


def test_cli_reports_a_fit_short_of_the_noise(tmp_path, capsys, monkeypatch):
    """`--noise-mpa` (calibration/misfit.py): zero iterations from a cohesion 20 % low, so the
    misfit is far above 0.05 MPa: the report warns and every interval is unbounded. The
    realization check (calibration/realization.py) then runs 4 forward runs around the fit and
    records their spread; the tiny scene's is below the noise, so the warning path is taken by
    declaring it dominant (the ~800-particle twin's is: docs/calibration.md)."""
    from calibration import misfit, realization

    out = tmp_path / "fit"
    argv = _argv(out, "--iterations", "0", "--screen", "1", "--noise-mpa", "0.05", "--start",
                 "cohesion_MPa=12", "--no-figures", "--realization", "4")
    monkeypatch.setattr(realization, "dominates", lambda spread, noise: True)
    assert cli.main_calibrate(cli.parse_args(argv)) == 0
    res = json.loads((out / "fit.json").read_text())
    m = res["report"]["misfit"]
    assert not m["consistent"] and m["rms_misfit_MPa"] > 0.5
    assert res["interval_3sigma"] == dict.fromkeys(make_synthetic.TRUTH)
    printed = capsys.readouterr().out
    assert "local minimum" in printed and realization.ADVICE in printed
    assert "warning: realization: 4 runs" in printed and misfit.ADVICE not in printed
    sp = m["realization"]
    assert sp["samples"] == 4 and len(sp["rms_misfit_samples_MPa"]) == 4
    assert 0 <= sp["std_post_peak_MPa"] < 0.05 <= sp["expected_floor_MPa"]  # tiny: not dominant
    with pytest.raises(ValueError, match="--realization = 1 is out of range"):
        cli.main_calibrate(cli.parse_args([*argv, "--realization", "1"]))


def test_cli_information_bound_in_fit_json_and_report(tmp_path, capsys):
    """`--information 2 --noise-mpa 0.1` after a zero-iteration 2-parameter fit of the tiny
    scene: 2 (P + 1) K = 12 runs, the bound of calibration/information.py per window in
    fit.json and report.txt. The whole curve holds the stations up to the peak, so its bound
    is at most theirs (a marginal carries no more information than the joint); refused
    without --noise-mpa and for K = 1, in one line each."""
    out = tmp_path / "fit"
    argv = _argv(out, "--iterations", "0", "--screen", "1", "--noise-mpa", "0.1",
                 "--no-figures", "--information", "2", fit="cohesion_MPa,softening_threshold")
    assert cli.main_calibrate(cli.parse_args(argv)) == 0
    res = json.loads((out / "fit.json").read_text())
    rec = res["information"]
    assert rec["runs"] == 12 and rec["samples"] == 2 and rec["noise_MPa"] == 0.1
    whole, pre = rec["windows"]
    assert (whole["window"], pre["window"]) == ("whole curve", "up to the peak")
    assert whole["stations"] == 36 and 0 < pre["stations"] < 36
    for k in range(2):
        assert whole["std"][k] is not None and whole["std"][k] > 0
        assert pre["std"][k] is None or whole["std"][k] <= pre["std"][k] * (1 + 1e-9)
        assert whole["half_width_3sigma"][k] == pytest.approx(3 * whole["std"][k])
    assert abs(whole["correlation"][0][1]) <= 1 + 1e-12
    assert "information bound (Cramer-Rao" in (out / "report.txt").read_text()
    assert "information bound: 12 forward runs" in capsys.readouterr().out
    base = [a for a in argv if a not in ("--noise-mpa", "0.1")]
    for extra, msg in (((), "^--information 2 without --noise-mpa"),
                       (("--noise-mpa", "0.1", "--information", "1"),
                        "^--information = 1 is out of range")):
        with pytest.raises(ValueError, match=msg):
            cli.main_calibrate(cli.parse_args([*base, *extra]))


def test_cli_multi_start_stops_when_two_fits_agree(tmp_path, capsys):
    """`--multi-start K`: the screened start first, then perturbations of it; with
    `--noise-mpa` the restarts end when two fits reach the stated noise with chi^2 within 9
    (one fit that reaches it is not enough: a local minimum can)."""
    out = tmp_path / "fit"
    base = ("--iterations", "0", "--screen", "3", "--multi-start", "2", "--no-figures",
            "--start", "cohesion_MPa=12")
    assert cli.main_calibrate(cli.parse_args(_argv(out, *base, "--noise-mpa", "0.05"))) == 0
    res = json.loads((out / "fit.json").read_text())
    printed = capsys.readouterr().out
    losses = [float(v) for v in printed.split("screened starts: loss ")[1].split(";")[0]
              .split(", ")]
    ms = res["multi_start"]
    assert len(ms) == 2  # neither zero-iteration fit reaches 0.05 MPa: both were fitted
    assert ms[0]["loss"] == pytest.approx(min(losses), rel=1e-3)  # printed to 4 digits
    assert res["screened_start"] == ms[0]["start"]
    assert [m["consistent"] for m in res["restarts"]["misfit"]] == [False, False]
    assert not res["restarts"]["agreed"]
    assert not any("restarts:" in w for w in res["warnings"])  # the misfit warning says it
    out2 = tmp_path / "fit2"  # a noise every start reaches: two fits agree, the third unneeded
    three = [a if a != "2" else "3" for a in base]
    assert cli.main_calibrate(cli.parse_args(_argv(out2, *three, "--noise-mpa", "50"))) == 0
    res2 = json.loads((out2 / "fit.json").read_text())
    assert len(res2["multi_start"]) == 2 and res2["restarts"]["agreed"]
    chi2 = [m["chi2"] for m in res2["restarts"]["misfit"]]
    assert abs(chi2[0] - chi2[1]) <= 9 and res2["restarts"]["misfit"][0]["noise_MPa"] == 50
    assert "1 start(s) not needed" in capsys.readouterr().out


def test_cli_adam_cosine_schedule_scales_the_second_step(tmp_path):
    """`--method adam --schedule cosine`: the rate decays from --learning-rate (step 1 as with
    a constant rate) to 0.525 x at step 2 of 2 (0.05 + 0.95 (1 + cos(pi / 2)) / 2), along the
    same Adam direction; the schedule needs Adam (one line otherwise)."""
    from calibration import transforms

    specs = transforms.specs(list(make_synthetic.TRUTH))
    z = {}
    for sched in ("constant", "cosine"):
        out = tmp_path / sched
        args = cli.parse_args(_argv(out, "--iterations", "2", "--method", "adam", "--screen",
                                    "1", "--no-figures", "--schedule", sched,
                                    "--start", "cohesion_MPa=13.5"))
        assert cli.main_calibrate(args) == 0
        hist = json.loads((out / "fit.json").read_text())["parameter_history"]
        z[sched] = np.stack([transforms.to_latent(specs, v) for v in hist])
    np.testing.assert_allclose(z["cosine"][1], z["constant"][1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(z["cosine"][2] - z["cosine"][1],
                               0.525 * (z["constant"][2] - z["constant"][1]), rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="--schedule cosine with --method lm: allowed only"):
        cli.main_calibrate(cli.parse_args(_argv(tmp_path / "f", "--schedule", "cosine")))


def test_cli_warns_when_no_restart_confirms_the_best_fit(tmp_path, monkeypatch):
    """Two restarts that both pass the noise test but lie chi^2 +32.7 apart (the measured
    local minimum 84.5 and the global one 51.8 at 60 dof): both fitted, the report warns and
    fit.json records them (the misfit statistics replaced by those numbers)."""
    from calibration import misfit

    chi2 = iter([84.5, 51.8, 51.8])  # the two fits, then the report's own noise check

    def fake(residuals_mpa, noise_mpa, n_params):
        c = next(chi2)
        return {"noise_MPa": noise_mpa, "rms_misfit_MPa": 0.1, "chi2": c, "dof": 60,
                "redchi": c / 60, "redchi_max": misfit.REDCHI_MAX,
                "consistent": c / 60 <= misfit.REDCHI_MAX}

    monkeypatch.setattr(misfit, "statistics", fake)
    out = tmp_path / "fit"
    args = cli.parse_args(_argv(out, "--iterations", "0", "--screen", "1", "--multi-start", "2",
                                "--no-figures", "--noise-mpa", "0.1"))
    assert cli.main_calibrate(args) == 0
    res = json.loads((out / "fit.json").read_text())
    assert len(res["multi_start"]) == 2 and not res["restarts"]["agreed"]
    assert [m["chi2"] for m in res["restarts"]["misfit"]] == [84.5, 51.8]
    (warn,) = [w for w in res["warnings"] if w.startswith("restarts:")]
    assert "2 fits, and none confirms the best one (chi^2 51.8" in warn and "+32.7" in warn


def test_cli_fd_mode_and_its_checks(tmp_path):
    """`--mode fd`: one LM iteration on forward differences; fit.json records the mode and
    the command line the step; bad steps and the ensemble get one line each."""
    out = tmp_path / "fit"
    args = cli.parse_args(_argv(out, "--iterations", "1", "--screen", "1", "--mode", "fd",
                                "--fd-step", "0.01", "--no-figures"))
    assert cli.main_calibrate(args) == 0
    res = json.loads((out / "fit.json").read_text())
    assert res["mode"] == "fd" and "--fd-step 0.01" in " ".join(res["command_line"])
    assert res["iterations"] >= 1 and np.isfinite(res["loss"])
    with pytest.raises(ValueError, match="--fd-step = 0.0 is out of range"):
        cli.main_calibrate(cli.parse_args(_argv(out, "--mode", "fd", "--fd-step", "0")))
    with pytest.raises(ValueError, match="--mode fd with --ensemble"):
        cli.main_calibrate(cli.parse_args(_argv(out, "--mode", "fd", "--ensemble", "2")))


def test_cli_bounds_narrow_the_fit_range(tmp_path):
    """`--bounds NAME=LO:HI` (case units) replaces the case key's range in the transform, the
    report and fit.json; out-of-range or unknown bounds, and a start outside, get one line."""
    out = tmp_path / "fit"
    args = cli.parse_args(_argv(out, "--iterations", "0", "--screen", "1", "--no-figures",
                                "--bounds", "cohesion_MPa=5:40", "--start", "cohesion_MPa=14"))
    assert cli.main_calibrate(args) == 0
    res = json.loads((out / "fit.json").read_text())
    assert res["bounds"]["cohesion_MPa"] == [5.0, 40.0]
    assert res["bounds"]["weibull_m"] == [0.0, 100.0]  # the case key's own range
    assert res["parameters"]["cohesion_MPa"] == pytest.approx(14.0, rel=1e-12)
    for bad, match in (("cohesion_MPa=5:2000", "expected cohesion_MPa=LO:HI with 0 <= LO"),
                       ("cohesion_MPa=5", "expected cohesion_MPa=LO:HI"),
                       ("friction_angle_deg=10:40", "not among the fitted parameters")):
        with pytest.raises(ValueError, match=match):
            cli.main_calibrate(cli.parse_args(_argv(out, "--bounds", bad)))
    with pytest.raises(ValueError, match=r"cohesion_MPa = 50.0 MPa is out of range: allowed"):
        cli.main_calibrate(cli.parse_args(_argv(out, "--bounds", "cohesion_MPa=5:40",
                                                "--start", "cohesion_MPa=50")))


def test_cli_search_stage_records_and_resumes(tmp_path, capsys):
    """`--search G`: CMA-ES generations from the start, the fit starts at its best point;
    fit.json records the search, a rerun with --resume draws nothing new."""
    out = tmp_path / "fit"
    base = ("--iterations", "0", "--search", "2", "--search-population", "4", "--no-figures",
            "--start", "cohesion_MPa=12", "--workers", "3", "--search-dtype", "case",
            "--multi-start", "1")
    assert cli.main_calibrate(cli.parse_args(_argv(out, *base))) == 0
    res = json.loads((out / "fit.json").read_text())
    printed = capsys.readouterr().out
    s = res["search"]
    assert s["generations"] == 2 and s["evaluations"] == 1 + 2 * 4
    assert s["workers"] == 3 and "9 float64 runs (3 at once)" in printed
    assert len(s["history"]["best_loss"]) == 3 and s["loss"] <= s["history"]["best_loss"][0]
    assert res["loss"] == pytest.approx(s["loss"], rel=1e-9)  # zero iterations from its point
    assert res["screened_start"] == pytest.approx(s["values"], rel=1e-12)
    assert "search generation 2" in printed and "screened starts" not in printed
    assert (out / "search_state.pkl").exists()
    for gone in ((), ("fit_state.json",)):  # the fit resumes, or the fit starts again
        for name in gone:
            (out / name).unlink()
        assert cli.main_calibrate(cli.parse_args(_argv(out, *base, "--resume"))) == 0
        assert "search generation" not in capsys.readouterr().out  # no new sample drawn
        again = json.loads((out / "fit.json").read_text())
        assert again["search"]["z"] == s["z"] and again["search"]["points"] == s["points"]
        assert again["loss"] == pytest.approx(res["loss"], rel=1e-12)


def test_cli_search_in_float32_then_the_fit_in_the_case_precision(tmp_path, capsys):
    """`--search-dtype float32`: the CMA-ES runs are float32, the fit and its report stay in
    the case's float64; both evaluate the same curve: at the search's best point the two
    losses (residuals relative to the peak stress) agree to 1e-3 of the peak in RMS."""
    out = tmp_path / "fit"
    base = ("--iterations", "0", "--search", "1", "--search-population", "4", "--no-figures",
            "--start", "cohesion_MPa=12", "--search-dtype", "float32", "--multi-start", "1")
    assert cli.main_calibrate(cli.parse_args(_argv(out, *base))) == 0
    res = json.loads((out / "fit.json").read_text())
    s = res["search"]
    assert s["dtype"] == "float32" and "5 float32 runs" in capsys.readouterr().out
    assert res["resolved_case"]["numerics"]["dtype"] == "float64"
    assert res["loss"] != s["loss"]  # two precisions, not one problem evaluated twice
    assert abs(np.sqrt(res["loss"]) - np.sqrt(s["loss"])) <= 1e-3


def test_cli_search_over_realizations_counts_its_runs_and_refuses_a_mixed_resume(tmp_path,
                                                                                   capsys):
    """`--search-realizations 2`: each CMA-ES sample is the mean curve of 2 runs (the start
    and 2 samples: 6 runs); its losses are kept out of the fit's pool of other minima; a
    resume of that search with one run per sample is refused (the losses would not compare)."""
    out = tmp_path / "fit"
    base = ("--iterations", "0", "--search", "1", "--search-population", "2", "--no-figures",
            "--start", "cohesion_MPa=12", "--search-dtype", "case", "--multi-start", "1")
    argv = _argv(out, *base, "--search-realizations", "2")
    assert cli.main_calibrate(cli.parse_args(argv)) == 0
    s = json.loads((out / "fit.json").read_text())["search"]
    assert s["realizations"] == 2 and s["runs"] == 6 and s["evaluations"] == 3
    assert "6 float64 runs" in capsys.readouterr().out
    with pytest.raises(ValueError, match="^--resume: the saved search .* minimised the loss of "
                                         "the mean curve over 2 realizations, this one loss"):
        cli.main_calibrate(cli.parse_args(_argv(out, *base, "--resume")))
    for extra, msg in ((("--search-realizations", "1"), "^--search-realizations = 1 is out"),
                       (("--search", "0", "--search-realizations", "2"),
                        "^--search-realizations 2 without --search: allowed")):
        with pytest.raises(ValueError, match=msg):
            cli.main_calibrate(cli.parse_args(_argv(tmp_path / "g", *extra)))


def test_cli_search_dtype_needs_a_search(tmp_path):
    with pytest.raises(ValueError, match="^--search-dtype float32 without --search: allowed"):
        cli.main_calibrate(cli.parse_args(_argv(tmp_path / "f", "--search-dtype", "float32")))


@pytest.mark.parametrize("opt, value", [("--search", "-1"), ("--search-population", "1"),
                                        ("--spread", "0.0"), ("--workers", "0")])
def test_cli_search_options_out_of_range(tmp_path, opt, value):
    with pytest.raises(ValueError, match=f"^{opt} = {value} is out of range: allowed"):
        cli.main_calibrate(cli.parse_args(_argv(tmp_path / "f", opt, value)))


def test_cli_search_restarts_double_the_population(tmp_path, capsys):
    """`--search G --multi-start K`: each restart searches again from the start with the next
    seed and twice the population, until two fits reach the stated noise and agree."""
    out = tmp_path / "fit"
    base = ("--iterations", "0", "--search", "1", "--search-population", "4", "--multi-start",
            "2", "--no-figures", "--start", "cohesion_MPa=12")
    assert cli.main_calibrate(cli.parse_args(_argv(out, *base, "--noise-mpa", "0.05"))) == 0
    res = json.loads((out / "fit.json").read_text())
    printed = capsys.readouterr().out
    assert len(res["multi_start"]) == 2  # neither zero-iteration fit reaches 0.05 MPa
    assert "search 0: " in printed and "generations of 4" in printed
    assert "search 1: " in printed and "generations of 8" in printed
    assert (out / "search_state.pkl.start1").exists() and (out / "fit_state.json.start1").exists()
    best = min(res["multi_start"], key=lambda m: m["loss"])
    assert res["search"]["values"] == pytest.approx(best["start"], rel=1e-12)
    out2 = tmp_path / "fit2"  # a noise every fit reaches: the second restart confirms the first
    three = [a if a != "2" else "3" for a in base]
    assert cli.main_calibrate(cli.parse_args(_argv(out2, *three, "--noise-mpa", "50"))) == 0
    assert len(json.loads((out2 / "fit.json").read_text())["multi_start"]) == 2
    assert "1 start(s) not needed" in capsys.readouterr().out
