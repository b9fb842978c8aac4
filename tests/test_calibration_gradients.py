"""Gradients of the sampled curve: jacfwd = central finite differences = checkpointed reverse
mode, on the tiny 45 deg scene run past its peak (float64, smooth model, sharpness 30).

One scene, one station count (36 = the run's record count) and one parameter set for every
calibration test, so each traced function compiles once per session.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration import analysis, curves, fit, losses, make_synthetic, transforms
from rocksph_jax.sph import integrate

FIELDS = analysis.FOUR_FIELDS
N_STATIONS = 36
# Central differences, steps relative to each parameter. Measured (docs/calibration.md): the
# curve bends on a ~1e-4 relative parameter scale after the peak (cracking events), so FD at 1e-3
# is off by 3-8 %, at 1e-4 by up to 5 %, at 1e-5 by <= 1 %, at 1e-6 by <= 0.4 %: FD converges to
# jacfwd as the step shrinks. Before the peak they agree to 1e-4 at a step of 1e-5.
FD_STEP = 1e-5
FD_TOL = {"pre_peak": 2e-3, "whole_curve": 0.03}


@pytest.fixture(scope="module")
def scene():
    s = make_synthetic.tiny_setup()
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    rec = curves.record_strains(s.model, s.params, s.n_steps)
    stations = curves.make_stations(curves.station_grid(rec[-1] / N_STATIONS, rec[-1],
                                                        N_STATIONS), rec)
    return s, st, stations


@pytest.fixture(scope="module")
def forward(scene):
    s, st, stations = scene
    return fit.curve_jacobian(s.model, s.params, st, s.n_steps, stations, FIELDS, "forward")


def test_scene_runs_past_the_peak(scene, forward):
    s, _, stations = scene
    y, _ = forward
    k = int(np.argmax(y))
    # a smooth platen contact whose switch width is a fraction of dx (not of the tiny contact
    # penetration) pre-loads the specimen at t = 0 and blows it apart: docs/calibration.md
    assert 5e6 < y[k] < 60e6, f"peak {y[k] / 1e6:.3g} MPa: smooth platen contact pre-load?"
    assert 3 < k < stations.n - 5, "the peak must lie inside the station range"
    assert y[-1] < 0.8 * y[k], "the curve must drop after the peak"


def test_jacfwd_matches_central_differences(scene, forward):
    s, st, stations = scene
    y, J = forward
    assert np.all(np.isfinite(J))
    pre = slice(0, int(np.argmax(y)) + 1)
    for j, f in enumerate(FIELDS):
        v = float(getattr(s.params, f))
        h = FD_STEP * abs(v)
        yp = fit.sampled_curve(s.model, s.params.replace(**{f: v + h}), st, s.n_steps, stations)
        ym = fit.sampled_curve(s.model, s.params.replace(**{f: v - h}), st, s.n_steps, stations)
        fd, ad = (yp - ym) / (2 * h), J[:, j]
        parts = {"whole_curve": slice(None)}
        if np.linalg.norm(ad[pre]) > 1e-3 * np.linalg.norm(ad):  # Weibull k, m: ~0 pre-peak
            parts["pre_peak"] = pre
        for part, sel in parts.items():
            err = np.linalg.norm(fd[sel] - ad[sel]) / np.linalg.norm(ad[sel])
            assert err < FD_TOL[part], f"{f}, {part}: |FD - jacfwd| / |jacfwd| = {err:.3g}"


def test_reverse_mode_matches_forward_mode(scene, forward):
    s, st, stations = scene
    y, _ = forward
    specs = transforms.specs(list(make_synthetic.TRUTH))
    target = losses.make_target(stations.strain, y * (1.0 + 0.1 * np.sin(40 * stations.strain)))
    probs = [fit.Problem(s.model, s.params, st, s.n_steps, specs, stations, target, mode=m)
             for m in ("forward", "reverse")]
    z = probs[0].latent(list(make_synthetic.TRUTH.values()))
    lf, gf, yf = probs[0].loss_and_grad(z)
    lr, gr, yr = probs[1].loss_and_grad(z)
    np.testing.assert_allclose(yr, yf, rtol=1e-12)
    assert lr == pytest.approx(lf, rel=1e-12)
    # the gradient's scale: L = |r|^2 with residuals normalised by the peak and z = O(1), so
    # dL/dz = 2 r . dr/dz ~ 2 sqrt(L) (not the compared gradient's own maximum)
    np.testing.assert_allclose(gr, gf, rtol=1e-7, atol=1e-9 * 2.0 * np.sqrt(lf))


def test_gradient_norm_history(scene):
    s, st, _ = scene
    h = analysis.gradient_norm_history(s.model, s.params, st, s.n_steps, FIELDS)
    assert h["finite"]
    n = len(h["strain"])
    assert len(h["norm_MPa"]) == n and np.asarray(h["jacobian_rel_MPa"]).shape == (n, 4)
    assert 0 < h["peak_index"] < n - 1
    assert h["max_norm_pre_peak_MPa"] > 0 and np.isfinite(h["post_over_pre"])


def test_jacobian_is_finite_far_from_the_platens():
    """A specimen tall enough that particles sit 12-24 dx from a platen, where the smooth
    contact's softplus tail is subnormal (~1e-200 in float64): the platen friction's split
    between the two reactions divided by it and made every tangent NaN from the first step
    (the ~800-particle twin of benchmarks/calibration.py, 20 x 40 mm). One record of steps."""
    s = make_synthetic.tiny_setup("specimen.height_mm=40", "flaws.0.centre_mm=[5.0,20.0]")
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    n = s.model.record_every
    rec = curves.record_strains(s.model, s.params, n)
    stations = curves.make_stations(np.array([0.5 * rec[-1], rec[-1]]), rec)
    _, J = fit.curve_jacobian(s.model, s.params, st, n, stations, FIELDS, "forward")
    assert np.all(np.isfinite(J)), J
