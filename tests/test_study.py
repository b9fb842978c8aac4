"""Parametric studies and batches: study files -> points, one compile per layout group, a vmapped
batch equal to single runs, the summary / figures / run files, crack initiation and the platen
friction check. Tiny specimens (10 x 20 mm, dx 2 mm: 50 particles) and short runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import tomllib

import numpy as np
import pytest

from rocksph_jax import cli, io
from rocksph_jax import studies as study
from rocksph_jax.case import config
from rocksph_jax.run import batch
from tests import _scales

TINY = ["specimen.width_mm=10", "specimen.height_mm=20", "specimen.dx_mm=2", "flaws=[]",
        "loading.final_strain=0.005", "numerics.chunk_steps=140"]  # 1120 steps = 8 chunks


def tiny_study(sweep, **opts) -> study.Study:
    raw = {"study": {"name": "t", "set": TINY, **opts}, "sweep": sweep}
    return study.study_from_dict(raw)


# ---- study files --------------------------------------------------------------------------


def test_grid_and_zip_points():
    s = tiny_study({"material.cohesion_MPa": [5.0, 10.0], "loading.platen_friction": [0.1, 0.5]})
    assert [p.values for p in s.points] == [
        {"material.cohesion_MPa": 5.0, "loading.platen_friction": 0.1},
        {"material.cohesion_MPa": 5.0, "loading.platen_friction": 0.5},
        {"material.cohesion_MPa": 10.0, "loading.platen_friction": 0.1},
        {"material.cohesion_MPa": 10.0, "loading.platen_friction": 0.5},
    ]
    p = s.points[3]
    assert p.case["material"]["cohesion_MPa"] == 10.0
    assert p.case["loading"]["platen_friction"] == 0.5
    assert p.case["specimen"]["width_mm"] == 10.0 and p.case["flaws"] == []
    assert p.case["meta"]["name"] == f"t-{p.name}"
    z = tiny_study({"material.cohesion_MPa": [5.0, 10.0], "loading.platen_friction": [0.1, 0.5]},
                   mode="zip")
    assert [tuple(p.values.values()) for p in z.points] == [(5.0, 0.1), (10.0, 0.5)]
    assert len(study.plan(s)) == 1  # Params-only sweep: one compile group


def test_flaw_keys_and_groups(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text(config.case_to_toml(config.load_case(None, [
        "specimen.width_mm=20", "specimen.height_mm=40", "specimen.dx_mm=2", "flaws=[]"])))
    f = tmp_path / "s.toml"
    f.write_text(textwrap.dedent(f"""
        [study]
        base = "{base.name}"
        set = ["flaws.0.length_mm=6", "flaws.0.width_mm=2", "flaws.0.centre_mm=[10.0, 20.0]"]
        [sweep]
        "flaws.0.angle_deg" = [0.0, 45.0]
        "material.cohesion_MPa" = [5.0, 8.0]
        """))
    s = study.load_study(f)
    assert s.name == "s" and len(s.points) == 4
    assert s.points[2].case["flaws"][0]["angle_deg"] == 45.0
    assert s.points[2].case["flaws"][0]["length_mm"] == 6.0
    groups = study.plan(s)
    assert groups == [[0, 1], [2, 3]]  # one compile per flaw angle; cohesions batched


@pytest.mark.parametrize("sweep, opts, match", [
    ({"material.cohesion_MPa": [5.0, -1.0]}, {}, r"point 1 .*material.cohesion_MPa"),
    ({"material.nope": [1.0]}, {}, r"unknown key material.nope"),
    ({"material.cohesion_MPa": [5.0], "loading.platen_friction": [0.1, 0.2]}, {"mode": "zip"},
     r"one length"),
    ({"material.cohesion_MPa": []}, {}, r"non-empty"),
    ({"material.cohesion_MPa": [5.0]}, {"mode": "random"}, r"study.mode"),
    ({"material.cohesion_MPa": [5.0]}, {"trend": "x.y"}, r"study.trend"),
    ({"material.cohesion_MPa": [5.0]}, {"batch": "gpu"}, r"batch mode"),
])
def test_study_errors_name_the_key(sweep, opts, match):
    with pytest.raises(ValueError, match=match):
        tiny_study(sweep, **opts)


def test_inline_base_and_unknown_study_key():
    raw = {"study": {"name": "i"}, "base": {"specimen": {"width_mm": 10.0, "height_mm": 20.0,
                                                         "dx_mm": 2.0}},
           "sweep": {"material.cohesion_MPa": [7.0]}}
    s = study.study_from_dict(raw)
    assert s.base_source == "inline" and s.points[0].case["specimen"]["width_mm"] == 10.0
    raw["study"]["colour"] = "red"
    with pytest.raises(ValueError, match="unknown key study.colour"):
        study.study_from_dict(raw)


def test_example_studies_resolve():
    here = os.path.join(os.path.dirname(__file__), "..", "examples", "studies")
    files = sorted(f for f in os.listdir(here) if f.endswith(".toml"))
    assert {"flaw_length.toml", "cohesion.toml", "friction.toml", "resolution.toml",
            "cohesion_threshold_30deg.toml", "cohesion_threshold_00deg.toml"} <= set(files)
    for f in files:
        s = study.load_study(os.path.join(here, f))
        assert s.points, f


# ---- batches ------------------------------------------------------------------------------


def test_vmapped_batch_equals_single_runs():
    """8 parameter sets through ONE vmapped compile give the curves of 8 single runs (float64:
    to round-off; the vmapped neighbour rebuild is a select, the numbers are the same)."""
    # all below the strength at which TINY's 0.5 % final strain ends the run before the peak
    # (~14 MPa cohesion with the artificial stress restricted to tension and damage)
    cohesions = np.linspace(4.0, 12.0, 8)
    setups = [config.build(config.load_case(None, TINY + ["numerics.dtype=float64",
                                                          "numerics.chunk_steps=560",
                                                          f"material.cohesion_MPa={c}"]))
              for c in cohesions]
    assert len(batch.group_setups(setups)) == 1
    vm = batch.run_batch(setups, mode="vmap", snapshots=0)
    lp = batch.run_batch(setups, mode="loop", snapshots=0)
    peaks = []
    for a, b in zip(vm, lp, strict=True):
        assert a.ok and b.ok and a.mode == "vmap" and b.mode == "loop"
        assert set(_scales.curve_scales(setups[0])) == set(io.CURVE_COLUMNS)
        _scales.assert_curves_close(a.curve, b.curve, setups[0], rtol=1e-9)
        np.testing.assert_array_equal(np.asarray(a.state.fail_mode), np.asarray(b.state.fail_mode))
        assert a.first_failure_steps == b.first_failure_steps
        peaks.append(b.curve["axial_stress_MPa"].max())
    assert np.all(np.diff(peaks) > 0)  # and the batch is not 8 copies of one run


def test_batch_refuses_mixed_layouts():
    a = config.build(config.load_case(None, TINY))
    b = config.build(config.load_case(None, TINY + ["specimen.height_mm=24"]))
    with pytest.raises(ValueError, match="group_setups"):
        batch.run_batch([a, b])


def test_sharded_batch_over_two_devices(tmp_path):
    """With two (host-emulated) devices the batch axis is sharded; 3 members pad to 4."""
    code = textwrap.dedent("""
        import jax, numpy as np
        from rocksph_jax.run import batch
        from rocksph_jax.case import config
        assert jax.device_count() == 2
        sets = ["specimen.width_mm=10", "specimen.height_mm=20", "specimen.dx_mm=2", "flaws=[]",
                "loading.final_strain=0.002", "numerics.chunk_steps=240"]
        s = [config.build(config.load_case(None, sets + [f"material.cohesion_MPa={c}"]))
             for c in (4.0, 6.0, 8.0)]
        v = batch.run_batch(s, mode="vmap", snapshots=0)
        l = batch.run_batch(s, mode="loop", snapshots=0)
        for a, b in zip(v, l):
            np.testing.assert_allclose(a.curve["axial_stress_MPa"], b.curve["axial_stress_MPa"],
                                       rtol=2e-4, atol=1e-3)
        print("OK", len(v))
        """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=240)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK 3" in out.stdout


# ---- a whole study ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    s = tiny_study({"material.cohesion_MPa": [5.0, 10.0], "loading.platen_friction": [0.0, 0.5]},
                   snapshots=2, trend="material.cohesion_MPa")
    res = study.run_study(s, out, progress=False)
    return s, out, res


def test_study_outputs(small_study):
    s, out, res = small_study
    assert not res.pending and len(res.rows) == 4
    for name in ("summary.csv", "summary.md", "curves.png", "trend.png", "damage_maps.png",
                 "study.toml"):
        assert (out / name).is_file(), name
    lines = [ln for ln in (out / "summary.csv").read_text().splitlines() if not ln.startswith("#")]
    header = lines[0].split(",")
    for col in ("point", "material.cohesion_MPa", "peak_stress_MPa", "peak_strain", "modulus_GPa",
                "crack_initiation_stress_MPa", "tangent_modulus_50_GPa", "poisson_ratio_50",
                "crack_damage_MPa", "residual_strength_MPa"):
        assert col in header
    assert len(lines) == 5
    for r in res.rows:
        assert r["status"] == "ok"
        run = io.read_run(out / "runs" / r["point"] / "run.h5")
        assert run["meta"]["case"]["material"]["cohesion_MPa"] == r["material.cohesion_MPa"]
        assert len(run["snapshots"]) >= 2
        assert np.isclose(run["curve"]["axial_stress_MPa"].max(), r["peak_stress_MPa"])
    by = {(r["material.cohesion_MPa"], r["loading.platen_friction"]): r for r in res.rows}
    assert by[(10.0, 0.0)]["peak_stress_MPa"] > 1.5 * by[(5.0, 0.0)]["peak_stress_MPa"]
    # elastic slope does not depend on cohesion (within 3 %)
    assert abs(by[(10.0, 0.0)]["modulus_GPa"] / by[(5.0, 0.0)]["modulus_GPa"] - 1) < 0.03
    for r in res.rows:  # the study row carries summary.json's report numbers
        lab = json.loads((out / "runs" / r["point"] / "summary.json").read_text())
        assert r["tangent_modulus_50_GPa"] == pytest.approx(lab["tangent_modulus_50_GPa"])
    # the resolved study reloads to the same points
    again = study.study_from_dict(tomllib.loads((out / "study.toml").read_text()))
    assert [p.case for p in again.points] == [p.case for p in s.points]


def test_crack_initiation_is_resolved_to_one_chunk(small_study):
    s, out, res = small_study
    for r in res.rows:
        data = json.loads((out / "runs" / r["point"] / "result.json").read_text())
        lo, hi = data["first_failure_steps"]
        assert hi - lo == 140  # one chunk (numerics.chunk_steps)
        stats = {st["step"]: st for st in data["chunk_stats"]}
        assert stats[hi]["n_tensile"] + stats[hi]["n_shear"] > 0
        assert lo == 0 or stats[lo]["n_tensile"] + stats[lo]["n_shear"] == 0
        assert 0 < r["crack_initiation_stress_MPa"] <= r["peak_stress_MPa"] + 1e-9
        assert r["crack_initiation_window_MPa"] >= 0 or r["crack_initiation_strain"] > \
            r["peak_strain"]


def test_platen_friction_opposes_slip_and_confines(small_study):
    """Coulomb friction on the contact rows points against their sliding velocity and towards
    the centre line (it resists the lateral expansion of the specimen ends)."""
    _, _, res = small_study
    rows = {r["loading.platen_friction"]: r for r in res.rows if r["material.cohesion_MPa"] == 10}
    fr = rows[0.5]
    # Coulomb friction sticks below mu |f_n| (contact.py): where no contact particle slides
    # there is no direction to check (nan), else every sliding one is opposed
    opposes = fr["friction_opposes_slip"]
    assert opposes == 1.0 or not np.isfinite(opposes)
    assert fr["friction_inward"] > 0.5
    assert fr["contact_outward_mm"] > 0  # the ends widen
    assert 0 < fr["friction_mobilised"] <= 0.5 + 1e-6
    assert not np.isfinite(rows[0.0]["friction_inward"])  # frictionless: no tangential force


def test_rerun_skips_done_points_and_collect(small_study, monkeypatch):
    s, out, _ = small_study

    def boom(*a, **k):
        raise AssertionError("a finished point was run again")

    monkeypatch.setattr(batch, "run_batch", boom)
    res = study.run_study(s, out, progress=False)
    assert len(res.rows) == 4
    res = study.collect(s, out)
    assert (out / "trend.png").is_file() and len(res.rows) == 4


def test_cli_study_list_and_collect(small_study, tmp_path, capsys):
    s, out, _ = small_study
    f = tmp_path / "t.toml"
    import tomli_w

    f.write_text(tomli_w.dumps({"study": {"name": "t", "set": TINY, "snapshots": 2,
                                          "trend": "material.cohesion_MPa"},
                                "sweep": {"material.cohesion_MPa": [5.0, 10.0],
                                          "loading.platen_friction": [0.0, 0.5]}}))
    assert cli.main(["study", str(f), "--list"]) == 0
    text = capsys.readouterr().out
    assert "4 point(s), 1 compile group(s)" in text
    assert cli.main(["study", str(f), "--out", str(out), "--collect"]) == 0
    assert "peak" in capsys.readouterr().out
    assert cli.main(["study", str(f), "--points", "9"]) == 2
    assert "--points" in capsys.readouterr().err
