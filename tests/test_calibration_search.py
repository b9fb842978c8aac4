"""The CMA-ES first stage (calibration.search): finds the global minimum of a rugged loss
where a local descent stops in the nearest pit, resumes identically, ranks NaN losses last,
runs a generation's samples at once on threads with the same result, and runs in stages that
hold some coordinates (`staged_search`)."""

import math
import threading

import numpy as np
import pytest

from calibration import search

pytest.importorskip("cmaes")


def rugged(z: np.ndarray) -> float:
    """A quadratic bowl (minimum at 0) with ripples of 0.1 latent wavelength: a local minimum
    every 0.1 out to |z| ~ 0.25 along each axis, like the crack events of a post-peak curve."""
    z = np.asarray(z, np.float64)
    return float(np.sum(z * z) + 0.008 * np.sum(1.0 - np.cos(2 * np.pi * z / 0.1)))


def local_descent(f, z, step=1e-3, iters=2000):
    """Gradient descent with central differences: stops in the nearest ripple."""
    z = np.array(z, np.float64)
    for _ in range(iters):
        g = np.array([(f(z + step * e) - f(z - step * e)) / (2 * step) for e in np.eye(z.size)])
        z -= 1e-3 * g
    return z


def test_cma_search_crosses_the_ripples_that_stop_a_local_descent():
    z0 = np.array([0.3, -0.25, 0.28, -0.22])  # a 20-30 % start in latent units
    z_local = local_descent(rugged, z0)
    assert np.max(np.abs(z_local)) > 0.15  # stuck far from the minimum
    res = search.cma_search(rugged, z0, sigma=0.3, generations=60, seed=0)
    assert np.max(np.abs(res.z)) < 0.05  # in the global pit (ripple half-width 0.05)
    assert res.loss < rugged(z_local)
    assert res.evaluations <= 1 + 60 * search.default_population(4)
    assert res.history["best_loss"] == sorted(res.history["best_loss"], reverse=True)


def test_cma_search_resumes_with_the_same_samples(tmp_path):
    f = tmp_path / "search_state.pkl"
    z0 = np.array([0.3, -0.2])
    full = search.cma_search(rugged, z0, generations=12, seed=3)
    part = search.cma_search(rugged, z0, generations=5, seed=3, state_file=f)
    assert part.generations == 5 and f.exists()
    done = search.cma_search(rugged, z0, generations=12, seed=3, state_file=f, resume=True)
    # the library saves the covariance as one triangle: identical up to its round-off
    np.testing.assert_allclose(done.z, full.z, rtol=0, atol=1e-9)  # latent units
    assert done.evaluations == full.evaluations
    for key in full.history:
        np.testing.assert_allclose(done.history[key], full.history[key], rtol=1e-9, atol=0)


def test_nan_losses_rank_last_and_never_win():
    def holed(z):  # NaN on half of the space, the minimum in the finite half
        return math.nan if z[0] < 0 else float((z[0] - 0.2) ** 2 + z[1] ** 2)

    for z0 in ([0.1, 0.1], [-0.1, 0.1]):  # a finite start, and a NaN one
        res = search.cma_search(holed, np.array(z0), sigma=0.3, generations=30, seed=1)
        assert math.isfinite(res.loss) and np.isnan(res.losses).any()
        assert abs(res.z[0] - 0.2) < 0.02 and abs(res.z[1]) < 0.02


def test_workers_run_samples_at_once_with_the_same_result():
    """`workers=3`: three samples are inside the loss together (a barrier of 3 that a
    one-after-another search would never pass), and every sample, loss and the best point
    are those of the sequential search."""
    barrier, calls = threading.Barrier(3, timeout=60), []

    def met(z):
        if calls:  # the start is evaluated alone, before the generations
            barrier.wait()  # BrokenBarrierError unless three calls overlap
        calls.append(1)
        return rugged(z)

    z0 = np.array([0.3, -0.25, 0.28, -0.22])
    one = search.cma_search(rugged, z0, generations=8, population=6, seed=2)
    par = search.cma_search(met, z0, generations=8, population=6, seed=2, workers=3)
    np.testing.assert_array_equal(par.points, one.points)
    np.testing.assert_array_equal(par.losses, one.losses)
    np.testing.assert_array_equal(par.z, one.z)
    assert par.history == one.history
    assert search.evaluate(rugged, list(one.points[:5]), workers=2) == list(one.losses[:5])


def test_first_alone_runs_the_first_point_on_the_calling_thread_before_the_others(tmp_path):
    """`first_alone`: the first point (whose run compiles the programs) runs on the calling
    thread and ends before any other starts; the rest still run at once, same values. A
    resumed search (no start evaluated) does that with its first generation's first sample."""
    main, log, lock = threading.get_ident(), [], threading.Lock()

    def traced(z):
        with lock:
            log.append(("start", threading.get_ident()))
        value = rugged(z)
        with lock:
            log.append(("end", threading.get_ident()))
        return value

    zs = [np.full(2, 0.1 * k) for k in range(5)]
    assert search.run_all(traced, zs, workers=2, first_alone=True) == [rugged(z) for z in zs]
    assert log[:2] == [("start", main), ("end", main)]
    assert all(ident != main for _, ident in log[2:])
    f = tmp_path / "search_state.pkl"
    search.cma_search(rugged, np.array([0.3, -0.2]), generations=2, seed=3, state_file=f)
    log.clear()
    search.cma_search(traced, np.array([0.3, -0.2]), generations=4, seed=3, state_file=f,
                      resume=True, workers=2)
    assert log[:2] == [("start", main), ("end", main)]  # the resumed generation's first sample
    assert sum(ident == main for _, ident in log) == 2  # then threads only


@pytest.mark.parametrize("kw, field", [({"generations": -1}, "generations"),
                                       ({"sigma": 0.0}, "sigma"),
                                       ({"population": 1}, "population"),
                                       ({"workers": 0}, "workers")])
def test_bad_settings_name_the_field(kw, field):
    with pytest.raises(ValueError, match=f"^{field} = .* out of range: allowed"):
        search.cma_search(rugged, np.zeros(2), **kw)


def test_a_stage_keeps_its_held_coordinates_at_the_start():
    z0 = np.array([0.3, -0.25, 0.28])
    res = search.cma_search(rugged, z0, sigma=0.3, generations=6, seed=0, free=[0, 2])
    np.testing.assert_array_equal(res.points[:, 1], z0[1])
    assert res.z[1] == z0[1] and res.mean[1] == z0[1]
    assert np.ptp(res.points[:, 0]) > 0.1 and np.ptp(res.points[:, 2]) > 0.1
    with pytest.raises(ValueError, match=r"^free = \[0, 3\] is out of range: allowed"):
        search.cma_search(rugged, z0, generations=1, free=[0, 3])


def valley(z: np.ndarray) -> float:
    """A narrow curved valley z1 = z0^2 with a shallow far end: a side pit at z = (0.6, 0.36,
    ...) of depth 0.02 and the minimum 0 at the origin (latent units)."""
    z = np.asarray(z, np.float64)
    side = 0.02 * (1.0 - np.exp(-np.sum((z - [0.6, 0.36, 0.0]) ** 2) / 0.02))
    return float(50 * (z[1] - z[0] ** 2) ** 2 + 0.1 * z[0] ** 2 + z[2] ** 2 + side - 0.02)


def test_staged_search_runs_its_stages_from_each_mean_and_resumes(tmp_path):
    names = ["cohesion_MPa", "softening_threshold", "tensile_strength_MPa"]
    stages = search.default_stages(names, 14)
    assert [s.held for s in stages] == [("softening_threshold",), ("tensile_strength_MPa",), ()]
    assert [s.generations for s in stages] == [4, 4, 6]
    assert search.default_stages(["cohesion_MPa", "tensile_strength_MPa"], 14) is None
    assert search.default_stages(["softening_threshold", "weibull_m"], 14) is None
    z0 = np.array([0.3, 0.2, -0.25])
    gens = []
    res = search.staged_search(valley, z0, names, stages, sigma=0.3, seed=0, population=6,
                               callback=lambda g, info: gens.append(g))
    assert gens == list(range(1, 15)) and res.generations == 14
    assert res.evaluations == 3 + 14 * 6 == len(res.points) == len(res.losses)
    first = res.points[1:1 + 4 * 6]
    np.testing.assert_array_equal(first[:, 1], z0[1])  # stage 0: softening threshold held
    second = res.points[2 + 4 * 6:2 + 8 * 6]
    assert np.ptp(second[:, 2]) == 0 and np.ptp(second[:, 1]) > 0  # stage 1: tensile held
    assert res.loss == res.losses.min() and valley(res.z) == res.loss
    f = tmp_path / "search_state.pkl"
    part = search.staged_search(valley, z0, names, stages[:2], sigma=0.3, seed=0,
                                population=6, state_file=f)
    assert part.generations == 8 and (tmp_path / "search_state.pkl.stage1").exists()
    again = search.staged_search(valley, z0, names, stages, sigma=0.3, seed=0, population=6,
                                 state_file=f, resume=True)
    np.testing.assert_allclose(again.z, res.z, rtol=0, atol=1e-9)
    assert again.evaluations == res.evaluations
    with pytest.raises(ValueError, match="held .* not fitted"):
        search.staged_search(valley, z0, ["a", "b", "c"], stages)
