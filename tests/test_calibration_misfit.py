"""`--noise-mpa`: the fit's station misfit against the stated measurement noise
(calibration/misfit.py) flags a fit that did not reach the noise level and reports its
intervals unbounded; a fit at the noise level keeps them. The command-line path:
tests/test_calibration_cli.py::test_cli_reports_a_fit_short_of_the_noise."""

from __future__ import annotations

import numpy as np
import pytest

from calibration import misfit


def _rep(n: int = 4) -> dict:
    return {"std": [0.1] * n, "interval": [[0.0, 1.0]] * n, "flags": [[] for _ in range(n)],
            "warnings": []}


def test_noise_level_misfit_keeps_the_intervals():
    rng = np.random.default_rng(3)
    z = rng.standard_normal(32)
    r = 0.1 * z * np.sqrt(28 / np.sum(z**2))  # residuals at the stated noise: chi^2 / dof = 1
    rep = _rep()
    out = misfit.noise_check(rep, [r], 0.1, 4)
    assert out["dof"] == 28 and out["consistent"]
    assert out["redchi"] == pytest.approx(1.0, rel=1e-12)
    assert rep["interval"][0] == [0.0, 1.0] and not rep["warnings"]


def test_misfit_above_the_noise_unbounds_every_interval():
    r = np.concatenate([np.full(16, 0.3), np.full(16, -0.3)])  # 3 x the noise everywhere
    rep = _rep()
    out = misfit.noise_check(rep, [r[:20], r[20:]], 0.1, 4)  # two curves, 32 stations
    assert out["redchi"] == pytest.approx(32 * 9 / 28) and not out["consistent"]
    assert rep["interval"] == [None] * 4 and rep["std"] == [None] * 4
    assert all("misfit > noise" in f for f in rep["flags"])
    assert "local minimum" in rep["warnings"][0] and "3 x the stated noise" in rep["warnings"][0]
