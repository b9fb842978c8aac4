"""The fit report's intervals on noisy twins of the tiny scene: every 3-sigma interval covers the
truth, the intervals are informative (not 'unbounded', < 25 % wide) and survive the check
against the loss at their ends (calibration/interval_check.py), and degenerate parameters are
flagged instead of given tiny intervals.

Count: 5 twins x 2 parameters = 10 intervals. Were the intervals honest Gaussian 3-sigma ones,
all 10 cover with probability 0.9973^10 = 0.97; the seeds are fixed, so the test is
deterministic. Intervals too small by 10x (the old +-1e-13-style answers) would miss in almost
every twin: the measured deviations are 0.1-1.8 sigma (docs/calibration.md). The fits start
5 % / 2 % off the truth: coverage is a property of the interval at the minimum; recovery from
far starts is measured by benchmarks/calibration.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import curves, fit, interval_check, losses, make_synthetic, report, transforms
from rocksph_jax.sph import integrate

NAMES = ["cohesion_MPa", "tensile_strength_MPa"]
NOISE_MPA = 0.2  # 1 % of the ~20 MPa peak: a clean digitised curve
SEEDS = range(5)
N_STATIONS = 36


@pytest.fixture(scope="module")
def scene():
    s = make_synthetic.tiny_setup()
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    rec = curves.record_strains(s.model, s.params, s.n_steps)
    stations = curves.make_stations(curves.station_grid(rec[-1] / N_STATIONS, rec[-1],
                                                        N_STATIONS), rec)
    y = fit.sampled_curve(s.model, s.params, st, s.n_steps, stations)
    return s, st, stations, y


def test_noisy_twins_three_sigma_intervals_cover_the_truth(scene):
    s, st, stations, y = scene
    specs = transforms.specs(NAMES)
    truth = transforms.params_value(s.params, specs, s.model)
    devs = []
    for seed in SEEDS:
        noisy = y + NOISE_MPA * 1e6 * np.random.default_rng(seed).standard_normal(y.shape)
        pb = fit.Problem(s.model, s.params, st, s.n_steps, specs, stations,
                         losses.make_target(stations.strain, noisy))
        res = fit.fit(pb, pb.latent(truth * np.array([1.05, 1.02])), method="lm",
                      iterations=20)
        r, J, _, _ = pb.outputs_jacobian(res.z)
        rep = report.uncertainty(specs, res.z, r, J)
        interval_check.check_intervals(pb, res.z, rep, r, J)  # the loss agrees at the ends
        assert rep["warnings"] == [], rep["warnings"]
        for name, t, iv, sd in zip(NAMES, truth, rep["interval"], rep["std"], strict=True):
            assert iv is not None and iv[0] <= t <= iv[1], (seed, name, t, iv)
            assert (iv[1] - iv[0]) / t < 0.25, (seed, name, iv)  # informative: < 25 % wide
            devs.append((res.values[NAMES.index(name)] - t) / sd)
    # not vacuous either: the errors are a sizeable fraction of the std somewhere
    assert max(abs(d) for d in devs) > 0.3, devs


def test_degenerate_pair_is_flagged_unbounded(scene):
    """log10 k and m from one curve at one rate: correlation ~ +1, both reported unbounded."""
    s, st, stations, y = scene
    specs = transforms.specs(["cohesion_MPa", "weibull_log10_k", "weibull_m"])
    noisy = y + NOISE_MPA * 1e6 * np.random.default_rng(0).standard_normal(y.shape)
    pb = fit.Problem(s.model, s.params, st, s.n_steps, specs, stations,
                     losses.make_target(stations.strain, noisy))
    z = pb.latent(transforms.params_value(s.params, specs))
    r, J, _, _ = pb.outputs_jacobian(z)
    rep = report.uncertainty(specs, z, r, J)
    assert rep["interval"][1] is None and rep["interval"][2] is None
    assert rep["std"][1] is None and rep["std"][2] is None
    assert any("weibull_log10_k and weibull_m are correlated" in w for w in rep["warnings"])
    text = report.format_report(rep, rep["values"], specs)
    assert "unbounded" in text and "warning:" in text and "d weibull_log10_k" in text
    # the weakest combination is (mostly) log10 k against m
    weak = rep["combinations"][-1]["vector"]
    assert abs(weak["d weibull_log10_k"]) + abs(weak["d ln weibull_m"]) > 0.9


def test_a_point_off_the_minimum_gets_no_interval():
    """Linear residuals r(z) = A z - b with noise: at the least-squares solution the Gauss-Newton
    step is ~0 sigma and both intervals are bounded; 3 sigma away along the first parameter
    (a fit that stalled there) that parameter is flagged "not at a minimum", unbounded."""
    specs = transforms.specs(NAMES)
    rng = np.random.default_rng(3)
    A = rng.standard_normal((40, 2)) * [1.0, 0.5]
    b = A @ np.array([2.7, 2.5]) + 0.01 * rng.standard_normal(40)
    z_min = np.linalg.lstsq(A, b, rcond=None)[0]
    rep = report.uncertainty(specs, z_min, A @ z_min - b, A)
    assert max(rep["gauss_newton_step_sigma"]) < 1e-6
    assert all(iv is not None for iv in rep["interval"]) and rep["warnings"] == []
    sd_z0 = np.sqrt(rep["covariance_scale"] * np.linalg.inv(A.T @ A)[0, 0])
    z_off = z_min + np.array([3.0 * sd_z0, 0.0])
    rep = report.uncertainty(specs, z_off, A @ z_off - b, A)
    assert rep["gauss_newton_step_sigma"][0] > report.GN_STEP_MAX
    assert rep["interval"][0] is None and "not at a minimum" in rep["flags"][0]
    assert any("not a stationary point" in w for w in rep["warnings"])


def test_a_point_just_off_the_minimum_gets_an_interval_around_both():
    """Linear residuals: 0.5 sigma off the least-squares solution along the first parameter
    (under GN_STEP_MAX: bounded) the interval spans the fit's and the minimum's, each +- 3
    sigma in z (the transform maps them monotonically); the second parameter's is unchanged."""
    specs = transforms.specs(NAMES)
    rng = np.random.default_rng(3)
    A = rng.standard_normal((40, 2)) * [1.0, 0.5]
    A[:, 1] -= A[:, 0] * (A[:, 0] @ A[:, 1]) / (A[:, 0] @ A[:, 0])  # uncoupled columns
    b = A @ np.array([2.7, 2.5]) + 0.01 * rng.standard_normal(40)
    z_min = np.linalg.lstsq(A, b, rcond=None)[0]
    rep0 = report.uncertainty(specs, z_min, A @ z_min - b, A)
    sd_z = np.sqrt(rep0["covariance_scale"] * np.diag(np.linalg.inv(A.T @ A)))
    z_off = z_min + np.array([0.5 * sd_z[0], 0.0])
    rep = report.uncertainty(specs, z_off, A @ z_off - b, A)
    scale = rep["covariance_scale"] / rep0["covariance_scale"]  # chi^2 grew by 0.25 sigma^2
    assert rep["gauss_newton_step_sigma"][0] == pytest.approx(0.5 / np.sqrt(scale), rel=1e-9)
    lo, hi = z_min[0] - 3 * sd_z[0] * np.sqrt(scale), z_off[0] + 3 * sd_z[0] * np.sqrt(scale)
    want = transforms.from_latent_np(specs[:1] * 2, np.array([lo, hi]))
    np.testing.assert_allclose(rep["interval"][0], sorted(want), rtol=1e-12)
    want1 = transforms.from_latent_np(specs[1:] * 2, z_min[1] + 3 * sd_z[1] * np.sqrt(scale)
                                      * np.array([-1.0, 1.0]))
    np.testing.assert_allclose(rep["interval"][1], sorted(want1), rtol=1e-9)


def test_another_point_that_fits_as_well_unbounds_the_parameter():
    """A linear least-squares model plus a second basin: a point outside parameter 0's
    interval whose loss is within level^2 (chi^2 scale) of the fit flags it, one above does
    not, and parameter 1 (inside its interval at both points) keeps its interval."""
    specs = transforms.specs(["cohesion_MPa", "tensile_strength_MPa"])
    rng = np.random.default_rng(3)
    A = rng.standard_normal((40, 2)) * [1.0, 0.5]
    b = A @ np.array([2.7, 2.5]) + 0.01 * rng.standard_normal(40)
    z_min = np.linalg.lstsq(A, b, rcond=None)[0]
    r = A @ z_min - b
    rep = report.uncertainty(specs, z_min, r, A)
    iv0 = rep["interval"][0]
    far = transforms.from_latent_np(specs, z_min) * [1.5, 1.0]  # outside interval 0 only
    assert far[0] > iv0[1] and rep["interval"][1][0] <= far[1] <= rep["interval"][1][1]
    per_chi2 = rep["covariance_scale"]  # loss of one unit of chi^2
    high = report.other_minima(rep, far[None], np.array([rep["chi2"] + 9.5 * per_chi2]))
    assert high == [] and rep["interval"][0] == iv0
    near = report.other_minima(rep, far[None], np.array([rep["chi2"] + 8.5 * per_chi2]))
    assert near == [0] and rep["interval"][0] is None and "another minimum" in rep["flags"][0]
    assert rep["interval"][1] is not None
    assert any("reaches beyond the Laplace interval" in w for w in rep["warnings"])


def test_another_minimum_of_m_unbounds_its_grady_kipp_partner_only():
    """The same linear model in (cohesion, tensile strength, m): a point that fits as well
    outside m's interval only flags m and its partner, the tensile strength (from one curve
    the pair can have a second minimum with another strength that no point reached); cohesion
    keeps its interval."""
    specs = transforms.specs(["cohesion_MPa", "tensile_strength_MPa", "weibull_m"])
    rng = np.random.default_rng(4)
    A = rng.standard_normal((40, 3)) * [1.0, 0.5, 0.3]
    b = A @ np.array([2.7, 2.5, 2.2]) + 0.01 * rng.standard_normal(40)
    z_min = np.linalg.lstsq(A, b, rcond=None)[0]
    rep = report.uncertainty(specs, z_min, A @ z_min - b, A)
    far = transforms.from_latent_np(specs, z_min) * [1.0, 1.0, 1.7]  # outside m's interval
    ivs = list(rep["interval"])
    assert far[2] > ivs[2][1] and all(ivs[i][0] <= far[i] <= ivs[i][1] for i in (0, 1))
    flagged = report.other_minima(rep, far[None], np.array([rep["chi2"]]))
    assert flagged == [2, 1]
    assert rep["interval"][0] == ivs[0] and rep["interval"][1] is None
    assert "another minimum of its Grady-Kipp partner" in rep["flags"][1]
    assert any(w.startswith("tensile_strength_MPa: weibull_m has another minimum")
               for w in rep["warnings"])


def test_an_interval_that_reaches_a_bound_is_unbounded_not_clipped():
    """A weakly determined parameter whose 3-sigma latent interval runs into the sigmoid's
    saturation: the bound, not the data, would end it; it is reported unbounded with a warning
    (the interval check, which evaluates the loss at the ends, then skips it)."""
    specs = transforms.specs(["cohesion_MPa", "weibull_m"])
    z = np.array([np.log(15.0 / 1000.0), np.log(7.0 / 100.0)])
    rng = np.random.default_rng(0)
    Jz = np.stack([rng.standard_normal(40), 1e-5 * rng.standard_normal(40)], axis=1)
    r = 0.01 * rng.standard_normal(40)
    rep = report.uncertainty(specs, z, r, Jz)
    assert rep["interval"][0] is not None and rep["std"][0] is not None
    assert rep["interval"][1] is None and rep["std"][1] is None
    assert "interval at bound" in rep["flags"][1]
    assert any(w.startswith("weibull_m: its 3-sigma interval reaches a bound of [0, 100]")
               for w in rep["warnings"]), rep["warnings"]
