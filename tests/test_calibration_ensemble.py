"""Calibration on a seed-ensemble mean (`rocksph calibrate ... --ensemble N`).

Scene: the 20 x 40 mm specimen at dx 2 mm (198 particles), an 8 mm flaw at 45 deg, platen
1 m/s, heterogeneity "weibull" at log10 k = 33, float64, smooth switches (sharpness 30), to
0.45 % strain (500 steps, dt 4.7e-7 s): the 4-seed mean peaks at ~18.1 MPa near 0.35 %.
"""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

from calibration import cli, curves, ensemble, losses, parts, problem, transforms
from rocksph_jax.case import config
from rocksph_jax.sph.materials.flaws import flaw_log_draws

jax.config.update("jax_enable_x64", True)

SETS = ["specimen.width_mm=20", "specimen.height_mm=40", "specimen.dx_mm=2",
        "flaws.0.length_mm=8", "flaws.0.centre_mm=[10.0,20.0]", "loading.platen_speed_m_s=1.0",
        "loading.final_strain=0.0045", 'material.heterogeneity="weibull"',
        "material.weibull_log10_k=33", 'numerics.dtype="float64"', "model.sharpness=30"]
N_STATIONS = 16
SEEDS = range(4)
TARGET_SEEDS = range(100, 104)


def _part(tmp, names, end: float = 0.0045):
    """A part on a placeholder curve to strain `end` (the run and stations only matter)."""
    dummy = tmp / "placeholder.csv"
    dummy.write_text(f"axial_strain,axial_stress_MPa\n0,0\n{end / 2!r},5\n{end!r},10\n")
    specs = transforms.specs(names)
    p = parts.build_part(None, dummy, SETS, specs, n_stations=N_STATIONS)
    z = p.problem.latent(transforms.params_value(p.problem.params, specs, p.setup.model))
    return p, z


@pytest.fixture(scope="module")
def target_curve(tmp_path_factory):
    """The twin's target: the mean curve of seeds 100..103 at the case's parameters (cohesion
    15 MPa), written as a curve file, and the case file."""
    d = tmp_path_factory.mktemp("ens")
    p, z = _part(d, ["cohesion_MPa"])
    tgt = ensemble.ensemble_problem(p.problem, TARGET_SEEDS, z, sigma_meas_pa=5e4)
    _, e, s = tgt.curve(z)
    curve = d / "target.csv"
    curve.write_text("axial_strain,axial_stress_MPa\n" + "".join(
        f"{float(a)!r},{float(b) / 1e6!r}\n" for a, b in zip(e, s, strict=True)))
    case = d / "case.toml"
    case.write_text(config.case_to_toml(config.load_case(None, SETS)))
    return case, curve, float(np.max(s))


def test_members_are_the_single_seed_runs_and_the_noise_model_weights(tmp_path):
    """Each member's station stress equals a single run of its seed (float64 round-off); the
    noise model sigma and the residuals equal their numpy formula on those per-seed curves."""
    p, z = _part(tmp_path, ["cohesion_MPa"])
    sigma_meas, m = 0.05e6, 4
    ep = ensemble.ensemble_problem(p.problem, SEEDS, z, sigma_meas_pa=sigma_meas,
                                   target_specimens=m)
    state = p.problem.state
    single = np.stack([dataclasses.replace(p.problem, state=state.replace(
        flaw_log_draw=np.asarray(flaw_log_draws(state.flaw_log_draw.shape[0], s)))).stress(z)
        for s in SEEDS])
    peak = float(np.max(single))
    assert peak > 10e6
    np.testing.assert_allclose(ep.members(z), single, rtol=0, atol=1e-9 * peak)  # round-off
    s_seed = np.std(single, axis=0, ddof=1)
    assert np.max(s_seed) > 0.01 * peak  # the seeds disagree somewhere (near the peak)
    sigma = np.sqrt(sigma_meas**2 + s_seed**2 / len(SEEDS) + s_seed**2 / m)
    np.testing.assert_allclose(ep.sigma_pa, sigma, rtol=0, atol=1e-9 * sigma_meas)
    r = (single.mean(axis=0) - np.asarray(p.problem.target.stress)) / sigma
    np.testing.assert_allclose(ep.residuals(z), r, rtol=0, atol=1e-6)  # residuals: 1 = 1 sigma
    # stations where the seeds agree (elastic start) weigh 1 / sigma_meas, the others less
    assert ep.sigma_pa[0] == pytest.approx(sigma_meas, rel=1e-12)
    assert np.max(ep.sigma_pa) > 2 * sigma_meas


def test_vmapped_members_equal_the_mapped_ones(tmp_path):
    """`--ensemble-batch vmap` (the accelerator default) gives the members of the sequential
    map (CPU default) to float64 round-off (the map's compile is the other tests')."""
    p, z = _part(tmp_path, ["cohesion_MPa"])
    ys = [ensemble.ensemble_problem(p.problem, SEEDS, z, sigma_meas_pa=5e4,
                                    batch=b).members(z) for b in ("map", "vmap")]
    peak = float(np.max(ys[0]))
    assert peak > 1e6
    np.testing.assert_allclose(ys[1], ys[0], rtol=0, atol=1e-9 * peak)


def test_ensemble_loss_gradient_matches_central_differences(tmp_path):
    """d chi^2 / d(cohesion, log10 k) of the 4-seed mean (jacfwd through the members) against
    central differences, float64, sharpness 30, stations up to 0.3 % strain (before the peak:
    after it the cracking cascade is chaotic, docs/heterogeneity.md)."""
    p, _ = _part(tmp_path, ["cohesion_MPa", "weibull_log10_k"])
    raw = p.problem
    rec = curves.record_strains(raw.model, raw.params, raw.n_steps)
    st = curves.make_stations(curves.station_grid(2e-4, 3e-3, N_STATIONS), rec)
    raw = dataclasses.replace(raw, specs=problem.raw_specs(["cohesion_pa", "weibull_log10_k"]),
                              stations=st, target=losses.make_target(st.strain, np.ones(st.n)))
    theta = np.array([15e6, 33.0])
    tgt = ensemble.ensemble_problem(raw, TARGET_SEEDS, theta, sigma_meas_pa=5e4)
    base = dataclasses.replace(raw, target=losses.make_target(st.strain, tgt.stress(theta)))
    theta0 = np.array([13.5e6, 33.3])
    ep = ensemble.ensemble_problem(base, SEEDS, theta0, sigma_meas_pa=5e4)
    loss, g, _ = ep.loss_and_grad(theta0)
    r, J, _, _ = ep.outputs_jacobian(theta0)
    assert loss > 1.0  # the start is off the target by more than the noise
    # steps: the smooth activation switch (width 1e-4 / 30 in strain) makes the loss curve
    # sharply in log10 k: its central difference needs ~1e-6 relative (docs/heterogeneity.md:
    # the error falls 0.21 -> 1.1e-3 -> 5e-5 MPa per unit at 1e-4, 1e-5, 1e-6)
    for j, h in enumerate((1e-5 * 13.5e6, 1e-6 * 33.3)):
        e = np.zeros(2)
        e[j] = h
        fd = (np.sum(ep.residuals(theta0 + e) ** 2)
              - np.sum(ep.residuals(theta0 - e) ** 2)) / (2 * h)
        # scale: |d chi^2 / d theta_j| <= 2 |r| |J_j| (Cauchy-Schwarz), independent of g
        scale = 2 * np.linalg.norm(r) * np.linalg.norm(J[:, j])
        assert abs(g[j]) > 0.05 * scale  # a gradient that matters
        assert abs(fd - g[j]) < 1e-4 * scale, (j, fd, g[j], scale)


def test_ensemble_refused_for_homogeneous_rock_and_bad_options(target_curve, tmp_path):
    case, curve, _ = target_curve
    base = [str(case), "--curve", str(curve), "--fit", "cohesion_MPa", "--out", str(tmp_path)]
    with pytest.raises(ValueError, match="material.heterogeneity = 'none'.*allowed"):
        cli.main_calibrate(cli.parse_args([*base, "--ensemble", "4", "--set",
                                           'material.heterogeneity="none"']))
    with pytest.raises(ValueError, match="--ensemble = 1 is out of range"):
        cli.main_calibrate(cli.parse_args([*base, "--ensemble", "1"]))
    with pytest.raises(ValueError, match="--target-specimens = 2 without --ensemble"):
        cli.main_calibrate(cli.parse_args([*base, "--target-specimens", "2"]))
    with pytest.raises(ValueError, match="--noise-mpa = 0.0 is out of range: allowed > 0"):
        cli.main_calibrate(cli.parse_args([*base, "--noise-mpa", "0"]))


@pytest.mark.slow
def test_twin_recovers_cohesion_within_its_interval(target_curve, tmp_path, capsys):
    """Twin: target = mean of seeds 100..103 at cohesion 15 MPa; `rocksph calibrate --ensemble 4`
    with seeds 0..3 (other rocks) from 12 MPa (-20 %), noise model with the target's own seed
    scatter (--target-specimens 4), `--profile 5`. The reported 3-sigma interval (Laplace,
    unless the curvature check flags it) and the profile interval must contain 15 MPa. Slow:
    two compiles (the members' run and its jacfwd), ~9 ensemble Jacobians and ~15 forward
    ensemble runs (4 members each): ~2 min on 2 shared cores (measured under load)."""
    case, curve, peak = target_curve
    out = tmp_path / "fit"
    argv = [str(case), "--curve", str(curve), "--fit", "cohesion_MPa", "--start",
            "cohesion_MPa=12", "--ensemble", "4", "--target-specimens", "4", "--noise-mpa",
            "0.05", "--screen", "1", "--iterations", "4", "--stations", str(N_STATIONS),
            "--profile", "3", "--no-figures", "--out", str(out)]
    assert cli.main_calibrate(cli.parse_args(argv)) == 0
    res = json.loads((out / "fit.json").read_text())
    ens = res["ensemble"]
    assert ens["seeds"] == [0, 1, 2, 3] and ens["target_specimens"] == 4
    assert ens["sigma_meas_MPa"] == pytest.approx(0.05)
    assert len(ens["noise_history"]) == 2  # start, one refresh at the fit
    assert res["report"]["absolute_sigma"]
    c = res["parameters"]["cohesion_MPa"]
    iv = res["interval_3sigma"]["cohesion_MPa"]
    assert abs(c - 12.0) > 1.0  # the fit moved
    if iv is None:  # the data cannot determine it: then the report must say so
        assert any("cohesion_MPa" in w for w in res["warnings"])
    else:
        assert iv[0] <= 15.0 <= iv[1], (c, iv)
    lo, hi = res["profile"]["interval"]  # None: unbounded on that side
    assert res["profile"]["name"] == "cohesion_MPa"
    assert (lo is None or lo <= 15.0) and (hi is None or 15.0 <= hi), (c, lo, hi)
    assert "noise model" in capsys.readouterr().out
