"""The one chunk loop under a vmapped batch, and the one writer of run files for study points.

* a ghost-band overflow in a vmapped batch grows the ghost capacity and reruns the chunk (it
  used to rerun forever); the grown run equals a run started at the grown capacity, bit for bit;
* a batched run whose particles run away stops each member with the speed guard's message,
  the same message as the one-after-another mode, and keeps its last good state;
* a study point's folder is written like a single run's (same run.h5 content, every file
  replaced atomically), and a stopped study point continues with `resume_run` to the curve of an
  uninterrupted single run, bit for bit.
Tiny specimens (10 x 20 mm, dx 2 mm: 50 particles), float32, CPU.
"""

from __future__ import annotations

import dataclasses
import os

import h5py
import numpy as np
import pytest

from rocksph_jax import studies
from rocksph_jax.case import config
from rocksph_jax.run import batch, chunks, pipeline

SETS = ["flaws=[]", "specimen.width_mm=10", "specimen.height_mm=20", "specimen.dx_mm=2",
        "loading.final_strain=0.006", "numerics.chunk_steps=100"]


@pytest.fixture(scope="module")
def setups():
    a = config.build(config.load_case(None, SETS))
    b = config.build(config.load_case(None, [*SETS, "loading.platen_friction=0.6"]))
    return a, b


def test_vmapped_ghost_band_overflow_grows_and_reruns(setups):
    small = [dataclasses.replace(s, model=s.model.replace(ghost_capacity=16)) for s in setups]
    grown = batch.run_batch(small, mode="vmap", snapshots=0)
    assert [r.error for r in grown] == [None, None]
    final = grown[0].model
    assert final.ghost_capacity > 16  # 16 -> 32 -> 64: two reruns of the first chunk
    n_rec = setups[0].n_steps // setups[0].model.record_every
    assert len(grown[0].curve["time_s"]) == n_rec
    ref = batch.run_batch([dataclasses.replace(s, model=final) for s in setups], mode="vmap",
                          snapshots=0)
    for g, r in zip(grown, ref, strict=True):
        for k, v in r.curve.items():
            np.testing.assert_array_equal(g.curve[k], v, err_msg=k)


def test_runaway_particle_in_a_batch_stops_with_the_guards_message(setups, monkeypatch):
    """Speed limit lowered to 0.5 m/s: the tiny specimen's fragments pass it at ~step 1100 (of
    ~1300), as in tests/test_guards.py for a single run."""
    c_l = float(setups[0].params.p_wave_speed_m_s)
    monkeypatch.setattr(chunks, "SPEED_LIMIT_OVER_CL", 0.5 / c_l)
    vm = batch.run_batch(list(setups), mode="vmap", snapshots=0)
    lp = batch.run_batch(list(setups), mode="loop", snapshots=0)
    assert any(v.error is not None for v in vm)
    n_steps, every = setups[0].n_steps, setups[0].model.record_every
    for v, lo in zip(vm, lp, strict=True):
        assert (v.error is None) == (lo.error is None)
        if v.error is None:
            assert int(v.state.step) == n_steps and len(v.curve["time_s"]) == n_steps // every
            continue
        goods = []
        for r in (v, lo):  # one guard, one message (its numbers agree to float32 round-off)
            assert r.error.startswith("particle speed") and "exceeds the limit 0.5 m/s" in r.error
            good = int(r.error.split("last good state is step ")[1].split(";")[0].split()[0])
            assert int(r.state.step) == good and 0 < good < n_steps
            assert len(r.curve["time_s"]) == good // every
            assert np.all(np.isfinite(np.asarray(r.state.u)))
            goods.append(good)
        assert goods[0] == goods[1]  # the same chunk trips it in both modes


def _h5_tree(path) -> dict:
    """Every dataset (value) and attribute of a run file, provenance left out."""
    out = {}

    def visit(name, obj):
        if name.startswith("provenance"):
            return
        if isinstance(obj, h5py.Dataset):
            out[name] = np.asarray(obj[()])
        for k, v in obj.attrs.items():
            out[f"{name}@{k}"] = v

    with h5py.File(path) as f:
        f.visititems(visit)
        for k, v in f.attrs.items():
            out[f"@{k}"] = v
    return out


def _replaced(monkeypatch) -> list[str]:
    """Names of the files that reach their place through os.replace (an atomic write)."""
    names: list[str] = []
    real = os.replace

    def spy(src, dst, *a, **k):
        names.append(os.path.basename(dst))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", spy)
    return names


def _point_study(snapshots: int) -> studies.Study:
    raw = {"study": {"name": "w", "set": SETS, "batch": "loop", "snapshots": snapshots},
           "sweep": {"material.cohesion_MPa": [15.0]}}
    return studies.study_from_dict(raw)


def test_a_study_point_writes_the_same_run_file_as_a_single_run(tmp_path, monkeypatch):
    s = _point_study(snapshots=3)
    point = s.points[0]
    written = _replaced(monkeypatch)
    studies.run_study(s, tmp_path / "study", progress=False, finalize=False)
    from_study = set(written)
    written.clear()
    single = tmp_path / "single"
    pipeline.run_case(config.build(point.case), single, progress=False, snapshots=3,
                      figures=False)
    assert {"case.toml", "run.h5", "stress_strain.csv"} <= from_study
    assert {"case.toml", "run.h5", "stress_strain.csv"} <= set(written)
    d = tmp_path / "study" / "runs" / point.name
    assert (d / "case.toml").read_text() == (single / "case.toml").read_text()
    a, b = _h5_tree(d / "run.h5"), _h5_tree(single / "run.h5")
    assert sorted(a) == sorted(b)
    assert "restart/model_grid_margin_m" in a and "restart/model_ghost_capacity" in a
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    strip = lambda p: [ln for ln in p.read_text().splitlines() if not ln.startswith("#")]  # noqa: E731
    assert strip(d / "stress_strain.csv") == strip(single / "stress_strain.csv")


def test_saving_every_chunk_appends_and_ends_with_the_file_of_one_write(tmp_path, monkeypatch,
                                                                         setups):
    """A run saved after every chunk (save_every_s 0: the first save writes run.h5 whole, the
    later ones replace the curve and restart data and append the new snapshots) ends with the
    same file as a run written once at the end."""
    import rocksph_jax.io as rio

    calls: list[str] = []
    for name in ("write_run", "update_run"):
        real = getattr(rio, name)
        monkeypatch.setattr(rio, name,
                            lambda *a, _r=real, _n=name, **k: (calls.append(_n), _r(*a, **k))[1])
    setup = setups[0]
    pipeline.run_case(setup, tmp_path / "every", progress=False, snapshots=3, figures=False,
                      save_every_s=0.0)
    n_chunks = -(-setup.n_steps // setup.chunk_steps)
    assert calls[0] == "write_run" and calls.count("write_run") == 1
    assert calls.count("update_run") == n_chunks  # one per later chunk, and the final save
    pipeline.run_case(setup, tmp_path / "once", progress=False, snapshots=3, figures=False,
                      save_every_s=1e9)
    a, b = _h5_tree(tmp_path / "every" / "run.h5"), _h5_tree(tmp_path / "once" / "run.h5")
    assert sorted(a) == sorted(b)
    assert sum(k.startswith("snapshots/") for k in a) > 3  # the 3 snapshots, field by field
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_a_stopped_study_point_restarts_to_the_uninterrupted_curve(tmp_path, monkeypatch):
    s = _point_study(snapshots=2)
    point = s.points[0]
    setup = config.build(point.case)
    c_l = float(setup.params.p_wave_speed_m_s)
    with monkeypatch.context() as m:
        m.setattr(chunks, "SPEED_LIMIT_OVER_CL", 0.5 / c_l)
        res = studies.run_study(s, tmp_path / "study", progress=False, finalize=False)
    assert res.rows[0]["status"].startswith("stopped: particle speed")
    run_file = tmp_path / "study" / "runs" / point.name / "run.h5"
    resumed = pipeline.resume_run(run_file, tmp_path / "resumed", progress=False, figures=False)
    assert 0 < resumed.n_steps_before < setup.n_steps
    whole = pipeline.run_case(setup, tmp_path / "whole", progress=False, figures=False)
    for k, v in whole.curve.items():
        np.testing.assert_array_equal(resumed.curve[k], v, err_msg=k)
