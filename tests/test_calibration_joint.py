"""Joint two-rate twin from the CLI: two curves of the tiny scene (platen 1 m/s and 0.1 m/s,
axial strain rates 50 /s and 5 /s) made by `rocksph run`, calibrated together with `rocksph
calibrate --joint`. One rate sees only the tensile strength at that rate (log10 k and m
correlated ~ +1); the strength's rate dependence sigma_t ~ rate^(3/(m+3)) separates m when two
rates a factor 10 apart are fitted together. At 2 and 1 m/s (the earlier pair) the peak does not
see the tensile strength (shear and inertia set it) and m is not recovered (docs/calibration.md,
"Joint fits")."""


from __future__ import annotations

import json

import pytest

from calibration import make_synthetic, tensile
from rocksph_jax import cli as rocksph_cli
from rocksph_jax.sph.materials import crack_speed
from tests._materials_helpers import rock

FAST = "loading.platen_speed_m_s=1.0"
SLOW = "loading.platen_speed_m_s=0.1"
# 10 % off, inside the truth's basin: this test checks that two rates fitted together
# determine m (and that the fitted case carries the log10 k they imply). From 20-30 % off LM
# alone stalls (the slow curve's loss is rough on the scale of its crack events); recovery from
# there with the CMA-ES first stage (`--search`) is measured by `benchmarks/calibration.py
# --scenes joint` (docs/calibration.md, "Joint fits"), not repeated here
START_M = 9.9
START_SIGMA_MPA = 13.7  # truth 12.47 MPa at 50 /s
RATE_1_S = 1.0 / 0.02  # the first curve's axial strain rate: platen 1 m/s, 20 mm high


def _run(out, *extra):
    sets = [a for s in (*make_synthetic.TINY_SETS, *extra) for a in ("--set", s)]
    assert rocksph_cli.main(["run", str(make_synthetic.EXAMPLE), *sets, "--out", str(out),
                             "--quiet", "--no-figures", "--snapshots", "2"]) == 0
    return out / "stress_strain.csv"


@pytest.mark.slow  # 134 s alone on 2 quiet cores (~65 s the two curves' compiles; 4 screened
# starts, then 3 LM iterations)
def test_joint_two_rate_twin_recovers_m(tmp_path, capsys):
    fast, slow = _run(tmp_path / "fast", FAST), _run(tmp_path / "slow", SLOW)
    sets = [a for s in (*make_synthetic.TINY_SETS, FAST) for a in ("--set", s)]
    out = tmp_path / "fit"
    argv = ["calibrate", str(make_synthetic.EXAMPLE), "--curve", str(fast), *sets,
            "--joint", f"{make_synthetic.EXAMPLE};{slow};{SLOW}",
            "--fit", "tensile_strength_MPa,weibull_m", "--start", f"weibull_m={START_M}",
            "--start", f"tensile_strength_MPa={START_SIGMA_MPA}",
            "--method", "lm", "--iterations", "15", "--window", "auto",
            "--post-drop", "0.15",  # the window it was measured with
            "--search", "0", "--mode", "forward",  # the screen and jacfwd, as measured
            "--no-figures",
            "--out", str(out)]
    assert rocksph_cli.main(argv) == 0
    res = json.loads((out / "fit.json").read_text())
    truth_m = make_synthetic.TRUTH["weibull_m"]
    assert res["start"]["weibull_m"] == pytest.approx(START_M)
    assert res["parameters"]["weibull_m"] == pytest.approx(truth_m, rel=0.05), res["message"]
    sigma_t = res["parameters"]["tensile_strength_MPa"]
    p = rock()  # the example's elastic constants are the Table 1 rock's
    truth = tensile.strength_pa(make_synthetic.TRUTH["weibull_log10_k"], truth_m,
                                p.youngs_modulus_pa, crack_speed(p), RATE_1_S)
    assert sigma_t == pytest.approx(float(truth) / 1e6, rel=0.02)
    # the fitted case's log10 k is the one that sigma_t and m give at the first curve's rate
    text = (out / res["curves"][0]["fitted_case_toml"]).read_text()
    line = next(ln for ln in text.splitlines() if ln.startswith("weibull_log10_k"))
    m = res["parameters"]["weibull_m"]
    expect = tensile.log10_k(sigma_t * 1e6, m, p.youngs_modulus_pa, crack_speed(p), RATE_1_S)
    assert float(line.split("=")[1]) == pytest.approx(float(expect), abs=1e-6)
    assert len(res["curves"]) == 2 and res["curves"][1]["sets"][-1] == SLOW
    assert (out / "fitted_case_1.toml").exists()
    assert "tensile_strength_MPa" in capsys.readouterr().out
