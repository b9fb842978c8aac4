"""The scan after a fit short of the noise (calibration/scan.py): the worst-determined
parameter by the Gauss-Newton covariance, the grid, the refit from its lowest point on an
analytic two-minimum problem, and `rocksph calibrate --scan K` on the tiny scene."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from calibration import cli, fit, make_synthetic, scan, starts
from tests.test_calibration_cli import _argv


@dataclasses.dataclass(frozen=True, eq=False)
class Pit:
    """r(z) = (z0 - 1, 1 - exp(-(z1 / 0.03)^2), 0.5 (z1 - 0.4)): in z1 a shelf (a local
    minimum at z1 ~ 0.4, loss ~ 1) and a pit 0.03 wide at z1 ~ 0 (loss ~ 0.04)."""

    names: tuple = ("a", "b")
    dtype = np.float64

    def values(self, z):
        return np.asarray(z, np.float64)

    def residuals(self, z):
        z = np.asarray(z, np.float64)
        return np.array([z[0] - 1.0, 1.0 - np.exp(-(z[1] / 0.03) ** 2), 0.5 * (z[1] - 0.4)])

    def outputs_jacobian(self, z, mode=None):
        z = np.asarray(z, np.float64)
        g = np.exp(-(z[1] / 0.03) ** 2)
        J = np.array([[1.0, 0.0], [0.0, 2.0 * z[1] / 0.03**2 * g], [0.0, 0.5]])
        r = self.residuals(z)
        return r, J, r, J

    def loss_and_grad(self, z):
        r, J, _, _ = self.outputs_jacobian(z)
        return float(r @ r), 2.0 * J.T @ r, r


def _fits(problem, z0):
    best = fit.fit(problem, np.asarray(z0, np.float64), method="lm", iterations=30)
    return starts.Fits(best, [best], best.z, None, np.zeros((0, 2)), np.zeros(0))


def test_worst_latent_is_the_largest_gauss_newton_variance():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(20, 4)) * np.array([1.0, 0.1, 3.0, 0.5])
    var = np.diag(np.linalg.inv(J.T @ J))
    assert scan.worst_latent(J) == int(np.argmax(var)) == 1
    J[:, 2] = 0.0  # a parameter the data do not see is the worst
    assert scan.worst_latent(J) == 2


def test_rescue_leaves_the_shelf_for_the_pit():
    """LM from z1 = 0.45 ends on the shelf (z1 ~ 0.4); the scan (+-0.5 latent, 0.02 apart)
    along b, the worst-determined there, finds the pit and the refit ends in it; from a fit
    already in the pit the scan keeps it and refits nothing."""
    pb = Pit()
    first = _fits(pb, [0.5, 0.45])
    assert first.best.z[1] == pytest.approx(0.4, abs=0.01) and first.best.loss > 0.9
    out = scan.rescue(pb, first, lambda z: fit.fit(pb, z, method="lm", iterations=30))
    rec = out.scan
    assert (rec["name"], rec["kept"], len(rec["losses"])) == ("b", "refit", 51)
    assert rec["offsets"][25] == 0.0 and rec["losses"][25] == pytest.approx(first.best.loss)
    assert abs(out.best.z[1]) < 0.03 and out.best.z[0] == pytest.approx(1.0, abs=1e-6)
    assert out.best.loss < 0.05 < first.best.loss
    assert out.results == first.results and len(out.losses) > 51

    def never(z):
        raise AssertionError("no refit from the grid's centre")

    kept = scan.rescue(pb, out._replace(scan=None), never, points=5)
    assert kept.best is out.best and kept.scan["kept"] == "fit" and kept.scan["refit"] is None


def test_cli_scan_after_a_fit_short_of_the_noise(tmp_path, capsys):
    """`--scan 3 --noise-mpa 0.05` after a zero-iteration cohesion fit from 20 % low (far above
    the noise): 7 runs along cohesion, the refit from the lowest (nearer the truth, 15 MPa) is
    kept; fit.json records the scan. At a noise the fit reaches (50 MPa) no scan runs; K out
    of range is refused in one line."""
    out = tmp_path / "fit"
    argv = _argv(out, "--iterations", "0", "--screen", "1", "--noise-mpa", "0.05", "--start",
                 "cohesion_MPa=12", "--no-figures", "--realization", "0", "--scan", "3",
                 fit="cohesion_MPa")
    assert cli.main_calibrate(cli.parse_args(argv)) == 0
    res = json.loads((out / "fit.json").read_text())
    rec = res["scan"]
    assert (rec["name"], len(rec["losses"]), rec["kept"]) == ("cohesion_MPa", 7, "refit")
    assert rec["values"][3] == pytest.approx(12.0, rel=1e-9)
    assert min(rec["losses"]) < rec["losses"][3]
    assert 12.0 < res["parameters"]["cohesion_MPa"] <= rec["values"][-1] * (1 + 1e-9)
    assert res["parameters"]["cohesion_MPa"] < make_synthetic.TRUTH["cohesion_MPa"]
    assert res["loss"] == pytest.approx(rec["refit"]["loss"])
    assert any(w.startswith("scan: the fit fell short") and "reported here" in w
               for w in res["warnings"])
    assert "scan of cohesion_MPa (the worst-determined): 7 runs" in capsys.readouterr().out
    out2 = tmp_path / "fit2"
    calm = [a if a != "0.05" else "50" for a in argv]
    assert cli.main_calibrate(cli.parse_args([*calm, "--out", str(out2)])) == 0
    assert json.loads((out2 / "fit.json").read_text())["scan"] is None
    with pytest.raises(ValueError, match="^--scan = 201 is out of range: allowed 0"):
        cli.main_calibrate(cli.parse_args([*argv, "--scan", "201"]))
