"""The CMA-ES first stage (calibration.search): finds the global minimum of a rugged loss
where a local descent stops in the nearest pit, resumes identically, ranks NaN losses last,
runs a generation's samples at once on threads with the same result."""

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
