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


def _stats(chi2: float, dof: int = 60) -> dict:
    return {"chi2": chi2, "dof": dof, "consistent": chi2 / dof <= misfit.REDCHI_MAX}


def test_restarts_agree_only_when_two_passing_fits_fit_equally_well():
    """The restart rule of `--multi-start --noise-mpa`: the two lowest chi^2 that pass the
    noise test within AGREE_DCHI2 = 9. The measured case: a local minimum at chi^2 84.5 (60
    dof, reduced 1.41: it passes) and the global one at 51.8 do not agree."""
    local, best = _stats(84.5), _stats(51.8)
    assert local["consistent"] and not misfit.agree([local])  # one fit confirms nothing
    assert not misfit.agree([local, best])
    assert misfit.agree([local, best, _stats(51.8 + 8.9)])  # a third restart confirms it
    assert not misfit.agree([best, _stats(200.0), _stats(51.8 + 9.1)])
    assert not misfit.agree([_stats(100.0), _stats(95.0)])  # both fail the noise test
    assert misfit.confirmation([best]) is None  # one fit: nothing to confirm
    assert misfit.confirmation([local, best, _stats(52.0)]) is None
    assert misfit.confirmation([_stats(100.0), _stats(95.0)]) is None  # noise_check says it
    warn = misfit.confirmation([local, best])
    assert "none confirms the best one (chi^2 51.8" in warn and "+32.7 above it" in warn
    assert "no other restart reaches" in misfit.confirmation([best, _stats(300.0)])
