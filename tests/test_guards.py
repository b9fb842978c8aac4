"""Runtime guards of the chunked driver: non-finite values, runaway speed, a particle leaving the
domain, neighbour overflow (recovered, or reported with the capacity needed), and what the
pipeline writes when a guard stops a run (the last good state and curve).

One tiny float32 scene (10 x 20 mm, dx 2 mm, 50 particles, chunks of 100 steps) shared by all
tests, so the chunk is compiled once; the overflow test compiles two more capacities.
"""

from __future__ import annotations

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax import cli, io
from rocksph_jax.case import config
from rocksph_jax.run import chunks
from rocksph_jax.sph.integrate import initial_state

SETS = ["flaws=[]", "specimen.width_mm=10", "specimen.height_mm=20", "specimen.dx_mm=2",
        "loading.final_strain=0.006", "numerics.chunk_steps=100", "meta.name=tiny"]


@pytest.fixture(scope="module")
def tiny():
    setup = config.build(config.load_case(None, SETS))
    state = initial_state(setup.model, setup.params, setup.particles.X0,
                          setup.particles.edge_weight)
    return setup, state


def _run(setup, state, n_steps, **kw):
    return chunks.run_chunked(setup.model, setup.params, state, n_steps, chunk_steps=100,
                              progress=False, **kw)


def test_nan_guard_names_step_time_particle_and_hands_over_the_last_good_state(tiny):
    setup, state = tiny
    first = _run(setup, state, 200)
    bad = first.state.replace(sigma=first.state.sigma.at[7, 1].set(jnp.nan))
    seen = {}

    def on_failure(model, st, good):
        seen["step"], seen["good"] = int(st.step), good

    with pytest.raises(chunks.SimulationError) as info:
        _run(setup, bad, 200, on_failure=on_failure)
    err = info.value
    assert err.kind == "non-finite" and err.last_good_step == 200 and seen["step"] == 200
    assert err.step == 220 and err.time_s == pytest.approx(220 * float(setup.params.dt_s))
    assert 0 <= err.particle < state.n
    msg = str(err)
    for s in ("non-finite", f"particle {err.particle}", "by step 220", "t = ",
              "last good state is step 200"):
        assert s in msg, (s, msg)
    assert int(err.state.step) == 200 and np.all(np.isfinite(np.asarray(err.state.u)))


def test_domain_guard_names_the_particle(tiny):
    setup, state = tiny
    far = state.replace(u=state.u.at[5].set(jnp.array([0.05, 0.0], state.u.dtype)))  # 50 mm
    with pytest.raises(chunks.SimulationError) as info:
        _run(setup, far, 200)
    err = info.value
    assert err.kind == "domain" and err.particle == 5 and err.step == 100
    assert "particle 5 left the domain by step 100" in str(err)
    assert "allowed up to 20 mm" in str(err) and err.last_good_step == 0


def test_speed_guard(tiny):
    setup, state = tiny
    # a rock 10^4 times denser (c_l / 100 = 16.6 m/s; same time step, same compiled chunk), the
    # whole specimen flung sideways at twice that P-wave speed: it stays inside the neighbour
    # grid (0.3 mm per record) and trips the speed guard at the first record
    params = setup.params.replace(density_kg_m3=setup.params.density_kg_m3 * 1e4)
    c_l = float(params.p_wave_speed_m_s)
    fast = state.replace(v=state.v.at[:, 0].set(2.0 * c_l))
    with pytest.raises(chunks.SimulationError) as info:
        chunks.run_chunked(setup.model, params, fast, 200, chunk_steps=100, progress=False)
    err = info.value
    assert err.kind == "speed" and err.step == 20 and err.last_good_step == 0
    assert f"the P-wave speed c_l = {c_l:.4g} m/s" in str(err)
    assert f"fastest particle at step 100: {err.particle}" in str(err)


def test_guard_stop_through_the_cli_writes_last_good_state_and_curve(tiny, tmp_path, capsys,
                                                                      monkeypatch):
    """A guard that trips mid-run (speed limit lowered to 0.5 m/s: the tiny specimen fails at
    ~step 1100): exit status 3, one line, and run.h5 / stress_strain.csv hold the curve and the
    restart state of the last good chunk."""
    setup, _ = tiny
    c_l = float(setup.params.p_wave_speed_m_s)
    monkeypatch.setattr(chunks, "SPEED_LIMIT_OVER_CL", 0.5 / c_l)
    case = tmp_path / "tiny.toml"
    case.write_text(config.case_to_toml(setup.case))
    out = tmp_path / "out"
    rc = cli.main(["run", str(case), "--out", str(out), "--quiet", "--no-figures"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 3 and len(err) == 1 and "Traceback" not in err[0]
    assert err[0].startswith("rocksph run: simulation stopped (speed): particle speed")
    good = int(err[0].split("last good state is step ")[1].split(";")[0])
    assert 0 < good < setup.n_steps and good % 100 == 0
    run = io.read_run(out / "run.h5")
    assert int(run["restart"]["step"]) == good
    n_rec = good // setup.model.record_every
    assert len(run["curve"]["time_s"]) == n_rec
    assert run["curve"]["time_s"][-1] == pytest.approx(good * setup.dt_s, rel=1e-6)
    assert run["snapshots"][-1]["step"] == good
    csv = io.read_curve_csv(out / "stress_strain.csv")
    for k in io.CURVE_COLUMNS:
        np.testing.assert_array_equal(csv[k], run["curve"][k])
    with h5py.File(out / "run.h5") as f:  # a valid, complete file
        assert f.attrs["format"] == io.FORMAT_NAME


def test_hopeless_overflow_reports_the_capacity_needed(tiny, monkeypatch):
    setup, _ = tiny
    model = setup.model.replace(neighbour_capacity=4)
    state = initial_state(model, setup.params, setup.particles.X0, setup.particles.edge_weight)
    assert bool(state.nbrs.overflow)
    need = int(state.nbrs.max_count)
    monkeypatch.setattr(chunks, "MAX_CAPACITY_FACTOR", 0.05)  # limit below the lattice count
    assert chunks.capacity_limits(model)[0] == 4
    with pytest.raises(chunks.SimulationError) as info:
        chunks.run_chunked(model, setup.params, state, 100, chunk_steps=100, progress=False)
    err = info.value
    assert err.kind == "capacity" and err.step == 0
    assert f"neighbour capacity needed {need} (limit 4" in str(err)
    assert f"set numerics.neighbour_capacity = {4 * -(-need // 4)}" in str(err)


def test_overflow_inside_a_chunk_is_recovered(tiny):
    """Capacity = the lattice count within the list radius 2.7 dx (20); the specimen is then
    squeezed vertically to 0.85 of its height (stress free), so the first in-scan rebuild finds
    26 neighbours: the chunk is rerun from its start with a larger table and the run completes."""
    setup, _ = tiny
    model = setup.model.replace(neighbour_capacity=20)
    state = initial_state(model, setup.params, setup.particles.X0, setup.particles.edge_weight)
    assert not bool(state.nbrs.overflow) and int(state.nbrs.max_count) == 20
    y = state.X0[:, 1] - 0.5 * model.height_m
    state = state.replace(u=state.u.at[:, 1].set(-0.15 * y))
    out = chunks.run_chunked(model, setup.params, state, 100, chunk_steps=100, progress=False)
    assert out.retries >= 1 and not bool(out.state.nbrs.overflow)
    assert out.model.neighbour_capacity >= int(out.state.nbrs.max_count) >= 26
    assert np.all(np.asarray(out.records.finite)) and int(out.state.step) == 100


def test_grid_grows_to_cover_escaped_particles(tiny):
    setup, state = tiny
    model = setup.model
    x3 = float(state.X0[3, 0])  # 7 mm; moved to x = -13 mm: beyond the 2 x 5.8 mm grid margin
    out = state.replace(u=state.u.at[3].set(jnp.array([-0.013 - x3, 0.0], state.u.dtype)))
    grown = chunks.grow_capacity(model, out)
    assert grown.grid_margin_m >= 0.013
    very = state.replace(u=state.u.at[3].set(jnp.array([-1.0, 0.0], state.u.dtype)))
    capped = chunks.grow_capacity(model, very).grid_margin_m
    assert capped <= chunks.DOMAIN_MARGIN * model.height_m + model.cutoff_m + 1e-12
