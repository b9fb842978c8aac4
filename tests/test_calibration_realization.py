"""The realization check of a fit that fails the misfit test (calibration/realization.py): the
spread against its numpy formula on a stand-in problem, the warning only where the spread past
the peak exceeds the stated noise. The command line: tests/test_calibration_cli.py
(`test_cli_reports_a_fit_short_of_the_noise`, the tiny scene, whose spread is below the noise:
recorded, no warning). The search objective `mean_loss` (`--search-realizations K`): against
its numpy formula, and steadier than one run on a stand-in with a crack-sequence term."""

from __future__ import annotations

import types

import numpy as np
import pytest

from calibration import realization


def _problem(chaos_mpa: float):
    """Two 'curves' of 6 stations, peak at station 2: stress (Pa) linear in z before the peak
    and, after it, plus a term of amplitude `chaos_mpa` that changes on a 1e-4 latent scale."""
    B = np.arange(12.0).reshape(6, 2) * 1e6

    def stress(z):
        y = B @ z + 1e6 * np.array([1.0, 3.0, 5.0, 4.0, 4.0, 3.0])
        y[3:] += chaos_mpa * 1e6 * np.sin(1e4 * (z[0] + 2 * z[1]) + np.arange(3))
        return y

    target = types.SimpleNamespace(stress=stress(np.zeros(2)))
    part = types.SimpleNamespace(stress=stress, target=target,
                                 stations=types.SimpleNamespace(n=6))
    return types.SimpleNamespace(problems=(part, part)), stress


def test_spread_is_the_std_over_seeded_offsets():
    pb, stress = _problem(0.3)
    z = np.array([0.1, -0.2])
    got = realization.spread(pb, z, samples=5, radius=0.002, seed=3, workers=2)
    dirs = np.random.default_rng(3).standard_normal((5, 2))
    dirs *= 0.002 / np.linalg.norm(dirs, axis=1, keepdims=True)
    ys = np.array([np.concatenate([stress(z + d)] * 2) for d in dirs])
    np.testing.assert_allclose(got["station_std_MPa"], np.std(ys, axis=0, ddof=1) / 1e6,
                               rtol=1e-12, atol=1e-15)
    meas = np.concatenate([stress(np.zeros(2))] * 2)
    np.testing.assert_allclose(got["rms_misfit_samples_MPa"],
                               np.sqrt(np.mean((ys - meas) ** 2, axis=1)) / 1e6, rtol=1e-12)
    assert got["std_post_peak_MPa"] > 0.1 > got["std_pre_peak_MPa"]
    with pytest.raises(ValueError, match="--realization = 1 is out of range"):
        realization.spread(pb, z, samples=1)


@pytest.mark.parametrize("chaos_mpa, warned", [(0.3, True), (0.001, False)])
def test_warning_only_where_the_spread_exceeds_the_noise(chaos_mpa, warned):
    pb, _ = _problem(chaos_mpa)
    sp = realization.spread(pb, np.zeros(2), samples=8, seed=0)
    misfit = {"noise_MPa": 0.05, "rms_misfit_MPa": 0.4}
    realization.record(misfit, sp)
    floor = np.sqrt(0.05**2 + np.mean(np.square(sp["station_std_MPa"])))
    assert misfit["realization"]["expected_floor_MPa"] == pytest.approx(floor, rel=1e-12)
    assert realization.dominates(sp, 0.05) == warned
    if warned:
        text = realization.note(misfit)
        assert "one realization of a crack sequence" in text and f"{floor:.3g} MPa" in text


class Crackling:
    """A station curve (32,) that is a linear response to the latent z plus one 'crack
    sequence': a pseudo-random vector of std 1 drawn afresh for any change of z beyond 1e-9,
    as past a flawed specimen's drop. The target is the curve at z = 0 (one realization)."""

    def __init__(self, gain: float = 150.0):
        self.G = gain * np.random.default_rng(0).standard_normal((32, 4)) / np.sqrt(32)
        self.calls = []
        self.target = self.stress(np.zeros(4))
        self.calls.clear()

    problems = property(lambda self: (self,))

    def stress(self, z):
        z = np.asarray(z, np.float64)
        self.calls.append(z)
        key = [int(k) % 2**32 for k in np.round(z * 1e9).astype(np.int64)]
        return self.G @ z + np.random.default_rng(key).standard_normal(32)

    def residuals_of(self, y):
        return np.asarray(y) - self.target


def test_mean_loss_is_the_loss_of_the_mean_curve_at_common_offsets():
    p = Crackling()
    z = np.array([0.02, -0.01, 0.03, 0.0])
    got = realization.mean_loss(p, z, 5, seed=3)
    offs = realization.offsets(4, 5, realization.RADIUS, 3)
    assert np.allclose(np.linalg.norm(offs, axis=1), realization.RADIUS, rtol=1e-12)
    assert len(p.calls) == 5 and np.allclose(np.stack(p.calls), z + offs, rtol=0, atol=1e-15)
    mean = np.mean([p.stress(z + o) for o in offs], axis=0)
    assert got == pytest.approx(float(np.sum((mean - p.target) ** 2)), rel=1e-12)
    # the same offsets at every point: two points are compared through the same perturbations
    p.calls.clear()
    realization.mean_loss(p, z + 0.01, 5, seed=3)
    assert np.allclose(np.stack(p.calls) - (z + 0.01), offs, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="^--search-realizations = 1 is out of range"):
        realization.mean_loss(p, z, 1)


def test_mean_over_realizations_steadies_the_loss_that_one_run_scatters():
    """At 20 points 0.1 % apart one run's loss scatters with the crack sequence; the loss of
    the mean curve over 8 runs scatters less than 0.6 x as much (~1 / sqrt(8) of the
    sequence's part), so nearby points can be ranked by the smooth part."""
    p = Crackling()
    rng = np.random.default_rng(1)
    d = np.array([0.5, -0.5, 0.5, 0.5]) * 0.02
    zs = [d + 0.001 * rng.standard_normal(4) for _ in range(20)]
    one = [float(np.sum(p.residuals_of(p.stress(z)) ** 2)) for z in zs]
    mean = [realization.mean_loss(p, z, 8) for z in zs]
    assert np.std(mean) < 0.6 * np.std(one)


def test_twin_points_bin_means_integrate_the_curve_per_bin():
    """benchmarks/twin_points.py `--bins`: the mean of a piecewise-linear curve over each bin
    (a line: its value at the bin's middle; a step: the weighted mean of its two levels)."""
    from tests._benchmarks import load

    tp = load("twin_points")
    edges = np.array([0.0, 0.25, 0.5, 1.0])
    line = tp.bin_means(np.array([0.0, 1.0]), np.array([0.0, 2.0]), edges)
    assert np.allclose(line, 2.0 * 0.5 * (edges[1:] + edges[:-1]), rtol=0, atol=1e-12)
    e, s = np.array([0.0, 0.6, 0.6 + 1e-12, 1.0]), np.array([3.0, 3.0, 1.0, 1.0])
    step = tp.bin_means(e, s, np.array([0.0, 0.5, 1.0]))
    assert np.allclose(step, [3.0, 0.2 * 3.0 + 0.8 * 1.0], rtol=0, atol=2e-3)


def test_information_bound_is_the_spread_of_the_best_estimate():
    """calibration/information.py: for a linear model y = J theta + e with correlated normal
    noise of covariance C, the generalised-least-squares estimate is efficient, so its spread
    over seeded draws is the Cramer-Rao bound (J^T C^-1 J)^-1 (std and correlation); an
    undetermined combination is infinite, not tiny; the normal probabilities follow (and
    benchmarks/twin_points.py's joint one for independent errors is their product)."""
    from math import erf, sqrt

    from calibration import information
    from tests._benchmarks import load

    rng = np.random.default_rng(3)
    S, P = 24, 3
    J = rng.standard_normal((S, P)) * np.array([2.0, 0.5, 1.0])
    J[:, 2] += 0.9 * J[:, 1]  # correlated columns, as cohesion and the softening threshold
    runs = rng.standard_normal((40, S)) @ (0.3 * np.tril(np.ones((S, S))) / S**0.5)
    C = information.realization_covariance(runs, 0.1, 0.5)
    sd, corr = information.bound(J, C)
    Ci = np.linalg.inv(C)
    gls = np.linalg.solve(J.T @ Ci @ J, J.T @ Ci)  # (P, S): the efficient linear estimate
    draws = rng.multivariate_normal(np.zeros(S), C, 20_000) @ gls.T
    assert np.allclose(np.std(draws, axis=0), sd, rtol=0.03, atol=0)
    assert np.allclose(np.corrcoef(draws.T), corr, rtol=0, atol=0.03)
    # the shrunk covariance: noise^2 on the diagonal plus half the off-diagonal sample covariance
    R = np.cov(runs, rowvar=False)
    assert np.allclose(np.diag(C), np.diag(R) + 0.01, rtol=0, atol=1e-12)
    assert np.allclose(C[0, 1], 0.5 * R[0, 1], rtol=0, atol=1e-12)
    sd_bad, _ = information.bound(np.column_stack([J[:, 0], J[:, 0]]), C)
    assert np.isinf(sd_bad).all()
    assert information.within_probability(np.array([sd[0]]), 0.5 * sd[0])[0] == pytest.approx(
        erf(0.5 / sqrt(2.0)), abs=1e-12)
    assert information.within_probability(np.array([np.inf]), 1.0)[0] == 0.0
    independent = load("twin_points").joint_within(np.array([1.0, 2.0]), np.eye(2), 1.5, 2)
    assert independent == pytest.approx(erf(1.5 / sqrt(2)) * erf(0.75 / sqrt(2)), abs=3e-3)
    with pytest.raises(ValueError, match="shrink"):
        information.realization_covariance(runs, 0.1, 1.5)


def test_information_removes_the_noise_of_an_estimated_jacobian():
    """`information.fisher` with the columns' noise covariance: over seeded draws of a noisy
    J (each column J_k + e_k, e_k ~ N(0, N)) the corrected J^T C^-1 J averages to the noiseless
    one, where the plain one is biased up by tr(C^-1 N) on the diagonal; a J that is all
    noise leaves no positive information, so `bound` reports every parameter undetermined."""
    from calibration import information

    rng = np.random.default_rng(7)
    S, P = 20, 3
    J = rng.standard_normal((S, P))
    C = np.diag(rng.uniform(0.5, 2.0, S))
    N = 0.3 * np.eye(S) + 0.1 * np.ones((S, S))
    draws = [J + rng.multivariate_normal(np.zeros(S), N, P).T for _ in range(4000)]
    plain = np.mean([information.fisher(Jd, C) for Jd in draws], axis=0)
    fixed = np.mean([information.fisher(Jd, C, N) for Jd in draws], axis=0)
    true = information.fisher(J, C)
    bias = np.trace(np.linalg.solve(C, N))
    assert np.allclose(np.diag(plain) - np.diag(true), bias, rtol=0.05, atol=0)
    assert np.allclose(fixed, true, rtol=0, atol=0.05 * np.abs(np.diag(true)).max())
    sd, corr = information.bound(rng.multivariate_normal(np.zeros(S), N, P).T, C, 4 * N)
    assert np.isinf(sd).all() and np.isnan(corr).all()
    # one strong column and two of noise alone: the first bounded (near its one-parameter
    # value), the other two undetermined
    Jm = np.column_stack([10 * J[:, 0], rng.multivariate_normal(np.zeros(S), N, 2).T])
    sd, corr = information.bound(Jm, C, N)
    assert np.isinf(sd[1:]).all() and np.isnan(corr[0, 1:]).all()
    assert sd[0] == pytest.approx(1 / np.sqrt(information.fisher(Jm[:, :1], C, N)[0, 0]), rel=0.1)
