"""Twin experiment and fit-loop mechanics on the tiny 45 deg scene (CPU-sized).

Twin: the curve is the solver's own at known parameters (the project defaults); the fit starts
30 % off in each of the four parameters and must recover all of them within 5 %. It uses
Levenberg-Marquardt on the jacfwd curve Jacobian (docs/calibration.md: identifiability).
"""

from __future__ import annotations

import json

import numpy as np
import optax
import pytest

from calibration import analysis, curves, fit, losses, make_synthetic, transforms
from rocksph_jax.sph import integrate

NAMES = list(make_synthetic.TRUTH)
TRUTH = np.array(list(make_synthetic.TRUTH.values()))
# 30 % off in each parameter. The signs matter (docs/calibration.md): cohesion and softening
# threshold trade off along one valley and log10 k and m along another; this start lies across
# both valleys. Starts along them ((1.3, 0.7, 1.3, 1.3)) can end in a local minimum.
START_FACTORS = np.array([0.7, 1.3, 0.7, 0.7])
N_STATIONS = 36  # same shapes as tests/test_calibration_gradients.py: one compile


@pytest.fixture(scope="module")
def twin():
    s = make_synthetic.tiny_setup()
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    rec = curves.record_strains(s.model, s.params, s.n_steps)
    stations = curves.make_stations(curves.station_grid(rec[-1] / N_STATIONS, rec[-1],
                                                        N_STATIONS), rec)
    specs = transforms.specs(NAMES)
    y = fit.sampled_curve(s.model, s.params, st, s.n_steps, stations)
    target = losses.make_target(stations.strain, y)
    return fit.Problem(s.model, s.params, st, s.n_steps, specs, stations, target)


def test_forward_runs_on_threads_equal_the_runs_one_after_another(twin):
    """`search.evaluate` (the search's and the screening's `--workers`): the solver's jitted
    runs called from three threads at once give the sequential losses, bit for bit."""
    from calibration import search, starts

    z0 = twin.latent(TRUTH)
    zs = [z0 + d for d in np.linspace(-0.2, 0.2, 6)[:, None] * np.array([1, -1, 1, -1])]
    loss = lambda z: starts._loss(twin, z)  # noqa: E731
    assert search.evaluate(loss, zs, workers=3) == [loss(z) for z in zs]


def test_twin_experiment_recovers_four_parameters(twin, tmp_path):
    z0 = twin.latent(TRUTH * START_FACTORS)
    res = fit.fit(twin, z0, method="lm", iterations=25, state_file=tmp_path / "lm.json")
    rel = res.values / TRUTH - 1.0
    assert np.all(np.abs(rel) < 0.05), dict(zip(NAMES, rel.round(4).tolist(), strict=True))
    assert res.loss < 1e-3 * res.history["loss"][0]
    state = json.loads((tmp_path / "lm.json").read_text())
    assert state["done"] and state["method"] == "lm" and state["names"] == NAMES
    # identifiability report at the optimum: finite, symmetric correlations in [-1, 1]
    info = analysis.analyse(twin, res.z)
    corr = np.asarray(info["correlation"])
    np.testing.assert_allclose(corr, corr.T, atol=1e-12)
    assert np.all(np.abs(corr) <= 1.0) and np.allclose(np.diag(corr), 1.0)
    assert np.all(np.isfinite(info["laplace_std"])) and info["condition_number"] > 1
    assert np.asarray(info["sensitivity"]).shape == (N_STATIONS, 4)


class _Interrupt(Exception):
    pass


def test_adam_resume_continues_identically(twin, tmp_path):
    z0 = twin.latent(TRUTH * np.array([1.1, 0.9, 1.0, 1.0]))
    kw = dict(method="adam", optimizer=optax.adam(0.05))
    full = fit.fit(twin, z0, iterations=1, state_file=tmp_path / "a.json", **kw)

    def stop_at_1(i, info):
        if i == 1:
            raise _Interrupt  # after iteration 1's state was written, like a killed process

    with pytest.raises(_Interrupt):
        fit.fit(twin, z0, iterations=1, state_file=tmp_path / "b.json", callback=stop_at_1,
                **kw)
    data = json.loads((tmp_path / "b.json").read_text())
    assert not data["done"] and data["iteration"] == 1 and len(data["history"]["loss"]) == 1
    resumed = fit.fit(twin, z0, iterations=1, state_file=tmp_path / "b.json", resume=True, **kw)
    assert resumed.iterations == full.iterations == 1 and len(full.history["loss"]) == 2
    assert resumed.history["loss"] == full.history["loss"]
    assert resumed.history["z"] == full.history["z"]
    assert full.history["loss"][-1] < full.history["loss"][0]
    # a finished state file is returned as is; a state of another method is refused
    again = fit.fit(twin, z0, iterations=1, state_file=tmp_path / "a.json", resume=True, **kw)
    assert again.history == full.history
    # ... and extended by more iterations: the same first iterates, then one more
    longer = fit.fit(twin, z0, iterations=2, state_file=tmp_path / "a.json", resume=True, **kw)
    assert longer.iterations == 2 and len(longer.history["loss"]) == 3
    assert longer.history["loss"][:2] == full.history["loss"]
    with pytest.raises(ValueError, match="method"):
        fit.fit(twin, z0, method="lm", iterations=1, state_file=tmp_path / "a.json",
                resume=True)


def test_multi_start_and_argument_checks(twin):
    z0 = twin.latent(TRUTH)
    starts = fit.random_starts(z0, 3, spread=0.2, seed=1)
    assert len(starts) == 3 and np.array_equal(starts[0], z0)
    np.testing.assert_array_equal(starts[2], fit.random_starts(z0, 3, spread=0.2, seed=1)[2])
    best, results = fit.multi_start(twin, starts[:2], method="adam", iterations=0)
    assert len(results) == 2 and best.loss == min(r.loss for r in results)
    assert best.loss == pytest.approx(0.0, abs=1e-20)  # the first start is the truth
    # `stop` (given the fits so far) ends the restarts: the later starts are not fitted
    seen = []
    best, results = fit.multi_start(twin, starts[::-1], method="adam", iterations=0,
                                    stop=lambda rs: seen.append(len(rs)) or rs[-1].loss < 1e-20)
    assert len(results) == 3 and best.loss < 1e-20  # the truth is the last start
    assert seen == [1, 2, 3]
    best, results = fit.multi_start(twin, starts, method="adam", iterations=0,
                                    stop=lambda rs: rs[-1].loss < 1e-20)
    assert len(results) == 1
    with pytest.raises(ValueError, match="method"):
        fit.fit(twin, z0, method="bfgs")
    with pytest.raises(ValueError, match="mode"):
        fit.Problem(twin.model, twin.params, twin.state, twin.n_steps, twin.specs,
                    twin.stations, twin.target, mode="sideways")


def test_residuals_match_the_jacobian_run(twin):
    """LM trial steps use `residuals` (one forward run); it must equal the residuals that the
    Jacobian evaluation returns at the same point."""
    z = twin.latent(TRUTH * np.array([1.05, 0.95, 1.0, 1.02]))
    r, _, _, _ = twin.outputs_jacobian(z)
    np.testing.assert_allclose(twin.residuals(z), r, rtol=1e-9, atol=1e-12)


def test_fd_mode_matches_jacfwd_before_the_peak(twin):
    """mode='fd' (forward differences of latent step fd_step): before the peak, where the curve
    is smooth, its Jacobian is jacfwd's to the step's truncation error; the residuals are the
    forward run's, and the loss gradient is 2 J^T r."""
    import dataclasses

    z = twin.latent(TRUTH * np.array([1.05, 0.95, 1.0, 1.02]))
    r, Jr, y, Jy = twin.outputs_jacobian(z)
    fd = dataclasses.replace(twin, mode="fd", fd_step=1e-5)
    r2, Jr2, y2, Jy2 = fd.outputs_jacobian(z)
    np.testing.assert_allclose(r2, r, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(y2, y, rtol=1e-9, atol=1e-3)  # Pa
    pre = slice(0, int(np.argmax(y)))
    scale = float(np.max(y))  # Pa per latent unit: the peak stress
    np.testing.assert_allclose(Jy2[pre], Jy[pre], rtol=0, atol=2e-3 * scale)
    loss, g, _ = fd.loss_and_grad(z)
    np.testing.assert_allclose(g, 2.0 * Jr2.T @ r2, rtol=1e-12)
    with pytest.raises(ValueError, match="fd_step"):
        dataclasses.replace(twin, mode="fd", fd_step=0.0)
    with pytest.raises(ValueError, match="raw SI"):
        fit.Problem.raw(twin.model, twin.params, twin.state, twin.n_steps, twin.stations,
                        ("cohesion_pa",), mode="fd")


def test_lbfgs_optax_direction_with_line_search(twin, tmp_path):
    """method='lbfgs': optax.lbfgs direction, Armijo backtracking on forward runs; every
    accepted step decreases the loss, and its state file resumes like Adam's."""
    z0 = twin.latent(TRUTH * np.array([1.1, 0.9, 1.0, 1.0]))
    res = fit.fit(twin, z0, method="lbfgs", iterations=4, state_file=tmp_path / "l.json")
    h = res.history["loss"]
    assert all(b < a for a, b in zip(h, h[1:], strict=False)), h
    assert res.loss < 0.1 * h[0], h
    assert res.status in ("converged", "iteration limit", "stalled")
    again = fit.fit(twin, z0, method="lbfgs", iterations=4, state_file=tmp_path / "l.json",
                    resume=True)
    assert again.history == res.history
