"""Profile of the worst-determined parameter (calibration/profile.py) on analytic problems:
for a linear model the profile interval equals the Laplace interval exactly; a parameter the
data bound on one side only gets an unbounded end and a warning."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calibration import profile


@dataclasses.dataclass(frozen=True, eq=False)
class Linear:
    """Residuals r(z) = A z - b (z latent = user values), the problem interface of `fit`."""

    A: np.ndarray
    b: np.ndarray
    names: tuple = ("a", "b", "c")
    dtype = np.float64

    def values(self, z):
        return np.asarray(z, np.float64)

    def residuals(self, z):
        return self.A @ np.asarray(z) - self.b

    def outputs_jacobian(self, z, mode=None):
        r = self.residuals(z)
        return r, self.A, r, self.A

    def loss_and_grad(self, z):
        r = self.residuals(z)
        return float(r @ r), 2.0 * self.A.T @ r, r


@dataclasses.dataclass(frozen=True, eq=False)
class OneSided(Linear):
    """Parameter 0 enters as softplus(20 z0) / 20: the data bound it above, not below."""

    def _g(self, z):
        z = np.asarray(z, np.float64).copy()
        z[0] = np.logaddexp(0.0, 20.0 * z[0]) / 20.0
        return z

    def residuals(self, z):
        return self.A @ self._g(z) - self.b

    def outputs_jacobian(self, z, mode=None):
        J = self.A.copy()
        J[:, 0] *= 1.0 / (1.0 + np.exp(-20.0 * np.asarray(z)[0]))
        r = self.residuals(z)
        return r, J, r, J

    def loss_and_grad(self, z):
        r, J, _, _ = self.outputs_jacobian(z)
        return float(r @ r), 2.0 * J.T @ r, r


def _data(seed=0, m=40):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, 3)) * [1.0, 3.0, 0.5]
    A[:, 2] += 0.6 * A[:, 0]  # correlated columns
    z_true = np.array([0.3, -0.2, 0.5])
    return A, A @ z_true + 0.05 * rng.normal(size=m)


def test_linear_profile_interval_equals_laplace():
    A, b = _data()
    pb = Linear(A, b)
    z_hat, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = pb.residuals(z_hat)
    chi2, dof = float(r @ r), A.shape[0] - 3
    cov = chi2 / dof * np.linalg.inv(A.T @ A)
    for k in range(3):
        sd = np.sqrt(cov[k, k])
        offsets = np.array([-4, -2, -1, 1, 2, 4]) * sd
        prof = profile.profile(pb, z_hat, k, chi2, dof, offsets=offsets, level=3.0)
        assert not prof["unbounded"]
        np.testing.assert_allclose(prof["interval"], [z_hat[k] - 3 * sd, z_hat[k] + 3 * sd],
                                   rtol=0, atol=1e-6 * sd)
        # delta is exactly quadratic: (d / sd)^2 at every grid point
        for row in prof["rows"]:
            assert row["delta"] == pytest.approx((row["offset"] / sd) ** 2, rel=1e-6)
            assert row["status"] == "converged"


def test_one_sided_parameter_is_unbounded_below():
    A, _ = _data(seed=1)
    z_true = np.array([-0.4, 0.1, 0.2])  # softplus(20 z0)/20 ~ 3e-5: the data cannot see z0 < 0
    pb = OneSided(A, None)
    b = A @ pb._g(z_true) + 0.01 * np.random.default_rng(2).normal(size=A.shape[0])
    pb = OneSided(A, b)
    z_hat = z_true.copy()
    r = pb.residuals(z_hat)
    chi2, dof = float(r @ r), A.shape[0] - 3
    prof = profile.profile(pb, z_hat, 0, chi2, dof, offsets=(-0.4, -0.2, -0.1, 0.2, 0.3, 0.4))
    lo, hi = prof["interval"]
    assert prof["unbounded"] and lo is None
    assert hi is not None and z_hat[0] < hi < z_hat[0] + 0.4
    text = "\n".join(profile.format_profile(prof, "MPa"))
    assert "unbounded" in text and "warning" in text


def test_worst_parameter_prefers_flagged_then_relative_std():
    rep = {"flags": [[], [], []], "std": [0.1, 0.5, 0.2], "values": [1.0, 10.0, 1.0]}
    assert profile.worst_parameter(rep) == 2  # 20 % beats 5 % and 10 %
    rep["flags"][1] = ["|corr| > 0.99"]
    assert profile.worst_parameter(rep) == 1


def test_profile_points_are_the_refitted_points_and_raise_no_false_alarm():
    """`profile.points` puts the pinned value back among the others: each row's chi^2 is the
    loss at its point. On a linear model the Laplace interval is exact, so no profile point
    inside the 3-sigma likelihood region lies outside it: `report.other_minima` flags none."""
    from calibration import report

    A, b = _data()
    pb = Linear(A, b)
    z_hat, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = pb.residuals(z_hat)
    chi2, dof = float(r @ r), A.shape[0] - 3
    sd = np.sqrt(chi2 / dof * np.linalg.inv(A.T @ A)[2, 2])
    prof = profile.profile(pb, z_hat, 2, chi2, dof, offsets=np.array([-4, -2.9, 2.9, 4]) * sd)
    vals, chi2s = profile.points(prof)
    assert vals.shape == (4, 3)
    for v, c in zip(vals, chi2s, strict=True):
        assert float(np.sum(pb.residuals(v) ** 2)) == pytest.approx(c, rel=1e-9)
    scale = chi2 / dof
    iv = [[z - 3 * s, z + 3 * s] for z, s in zip(
        z_hat, np.sqrt(np.diag(scale * np.linalg.inv(A.T @ A))), strict=True)]
    rep = {"names": list(pb.names), "units": ["", "", ""], "interval": iv, "level": 3.0,
           "chi2": chi2, "covariance_scale": scale, "std": [1.0] * 3, "flags": [[], [], []],
           "warnings": []}
    assert report.other_minima(rep, vals, chi2s) == []
    assert rep["warnings"] == []
