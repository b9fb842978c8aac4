"""The interval check (calibration/interval_check.py) on least-squares models whose loss is known
exactly: a linear model keeps its intervals and its quadratic model predicts the loss exactly;
a loss that is the linear one plus narrow pits (a Jacobian much steeper than the loss, as past
the drop of a cracking curve) and a loss that barely rises are flagged; a loss steeper than its
model keeps the (conservative) interval. The twins: tests/test_calibration_report.py runs the
check on the tiny scene's noisy fits, where every interval survives it."""

from __future__ import annotations

import numpy as np
import pytest

from calibration import interval_check, report, transforms

NAMES = ["cohesion_MPa", "tensile_strength_MPa"]


class _Linear:
    """residuals(z) = A z - b + bump(z): a stand-in for `fit.Problem` (values / latent /
    residuals) with the bounded transforms of two real parameters."""

    def __init__(self, bump=lambda z: 0.0, coupled: bool = False):
        rng = np.random.default_rng(3)
        self.specs = transforms.specs(NAMES)
        self.A = rng.standard_normal((40, 2)) * [1.0, 0.5]
        if coupled:  # a valley (correlation ~0.98), like cohesion and eps_t
            self.A[:, 1] = self.A[:, 0] + 0.4 * self.A[:, 1]
        self.b = self.A @ np.array([2.7, 2.5]) + 0.01 * rng.standard_normal(40)
        self.bump = bump

    def values(self, z):
        return transforms.from_latent_np(self.specs, z)

    def latent(self, x):
        return transforms.to_latent(self.specs, x)

    def residuals(self, z):
        return self.A @ z - self.b + self.bump(np.asarray(z))


def _fit(pb, Jz=None):
    z = np.linalg.lstsq(pb.A, pb.b, rcond=None)[0]
    r, J = pb.residuals(z), pb.A if Jz is None else Jz
    return z, r, J, report.uncertainty(pb.specs, z, r, J)


def test_linear_model_keeps_its_intervals_and_predicts_the_rise():
    pb = _Linear()
    z, r, J, rep = _fit(pb)
    kept = list(rep["interval"])
    interval_check.check_intervals(pb, z, rep, r, J)
    assert rep["interval"] == kept and rep["warnings"] == []
    for name in NAMES:
        got = rep["interval_check"][name]
        np.testing.assert_allclose(got["delta_chi2"], got["delta_chi2_model"], rtol=1e-6)
        assert min(got["delta_chi2"]) >= rep["level"] ** 2 * (1 - 1e-6)  # others held


def test_a_jacobian_much_steeper_than_the_loss_is_flagged():
    """In a valley (correlation ~0.98) the report sees J = 6 A (the slope of the nearest
    narrow pit) while the loss is the linear one: the intervals are ~6 x too narrow, yet the
    loss at their ends (others held, across the valley) still rises by more than level^2 / 4;
    it rises ~36 x less than the quadratic model says, and that flags them."""
    pb = _Linear(coupled=True)
    z, r, _, _ = _fit(pb)
    rep = report.uncertainty(pb.specs, z, r, 6.0 * pb.A)
    interval_check.check_intervals(pb, z, rep, r, 6.0 * pb.A)
    assert rep["interval"] == [None, None] and rep["std"] == [None, None]
    assert all("quadratic model fails" in f for f in rep["flags"])
    ratio = np.divide(*[rep["interval_check"][NAMES[0]][k]
                        for k in ("delta_chi2", "delta_chi2_model")])
    assert np.all(ratio < 1 / interval_check.MODEL_RATIO), ratio
    assert min(rep["interval_check"][NAMES[0]]["delta_chi2"]) > (
        interval_check.CURVATURE_FRACTION * rep["level"] ** 2)  # not the other rule
    assert any("the width of one narrow pit" in w for w in rep["warnings"])


def test_a_loss_that_barely_rises_is_flagged_too_narrow():
    """The loss is flat in parameter 0 beyond a tiny neighbourhood (its residuals stop
    following z_0), while the report's J says it is linear: flagged 'interval too narrow'."""
    z_min = np.linalg.lstsq(_Linear().A, _Linear().b, rcond=None)[0]

    def bump(z):  # cancel the linear change in z_0 away from the minimum
        return -_Linear().A[:, 0] * (z[0] - z_min[0])

    pb = _Linear(bump)
    z, r, J, rep = _fit(pb, _Linear().A)
    interval_check.check_intervals(pb, z, rep, r, J)
    assert rep["interval"][0] is None and "interval too narrow" in rep["flags"][0]
    assert rep["interval"][1] is not None  # parameter 1 keeps its interval


def test_a_loss_steeper_than_its_model_keeps_the_interval():
    """J = A / 3: intervals ~3 x too wide, the loss at their ends rises ~9 x more than the model
    predicts: conservative, kept."""
    pb = _Linear()
    z, r, _, _ = _fit(pb)
    rep = report.uncertainty(pb.specs, z, r, pb.A / 3.0)
    kept = list(rep["interval"])
    interval_check.check_intervals(pb, z, rep, r, pb.A / 3.0)
    assert rep["interval"] == kept
    got = rep["interval_check"][NAMES[0]]
    assert np.all(np.array(got["delta_chi2"]) > 4 * np.array(got["delta_chi2_model"]))


@pytest.mark.parametrize("flag", ["at bound", "misfit > noise"])
def test_an_unbounded_parameter_costs_no_run(flag):
    pb = _Linear()
    calls = []
    residuals = pb.residuals
    pb.residuals = lambda z: calls.append(1) or residuals(z)  # type: ignore[method-assign]
    z, r, J, rep = _fit(pb)
    calls.clear()
    report.unbound(rep, 0, flag)
    interval_check.check_intervals(pb, z, rep, r, J)
    assert len(calls) == 2 and list(rep["interval_check"]) == [NAMES[1]]
