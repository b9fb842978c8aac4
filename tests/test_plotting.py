"""Tests of rocksph_jax.report.figures on synthetic snapshots and curves (no solver run): every
figure is written as a non-empty PNG/GIF, atomically, without pyplot."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from rocksph_jax import io
from rocksph_jax.report import figures as plotting

DX = 2.5e-3  # m
PNG = b"\x89PNG\r\n\x1a\n"


def synthetic_snapshot(step: int = 100, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(20) * DX + DX / 2, np.arange(40) * DX + DX / 2)
    X0 = np.column_stack([x.ravel(), y.ravel()])
    keep = ~((np.abs(X0[:, 0] - 0.025) < 0.007) & (np.abs(X0[:, 1] - 0.05) < 0.001 + DX / 2))
    X0 = X0[keep]
    n = len(X0)
    u = np.column_stack([2e-4 * (X0[:, 0] - 0.025), -1e-3 * X0[:, 1]]) * (step / 100)
    stress = rng.normal(0.0, 1e6, (n, 4))
    stress[:, 1] -= 30e6
    band = np.abs((X0[:, 1] - 0.05) - (X0[:, 0] - 0.025)) < 0.004 * step / 100
    mode = np.where(band, 1 + (X0[:, 0] > 0.025), 0).astype(np.int32)
    return {
        "step": step, "time_s": step * 1e-6, "positions": X0 + u, "displacement": u,
        "stress": stress, "damage": np.where(band, rng.uniform(0.5, 1, n), 0.0),
        "plastic_strain": np.where(mode == 2, 1e-3, 0.0), "fail_mode": mode,
    }


def synthetic_curve(n: int = 60) -> dict:
    e = np.linspace(0.0, 0.012, n)
    s = 6240.0 * e * np.exp(-((e / 0.009) ** 4))
    return {
        "axial_strain": e, "axial_stress_MPa": s, "lateral_strain": -0.247 * e,
        "time_s": e * 0.5, "top_force_N_per_m": s * 5e4, "bottom_force_N_per_m": s * 4.9e4,
        "kinetic_energy": 1e-3 * e, "external_work": 2.5e3 * s * e,
    }


def _is_png(path) -> bool:
    data = path.read_bytes()
    return data[:8] == PNG and len(data) > 2000


def test_synthetic_plot_curve_with_experiment(tmp_path):
    c = synthetic_curve()
    p = plotting.plot_curve(c, tmp_path / "curve.png", experimental=(c["axial_strain"][::5],
                            c["axial_stress_MPa"][::5] * 1.05), title="synthetic")
    assert _is_png(p)
    assert _is_png(plotting.plot_curve(c, tmp_path / "plain.png"))
    assert _is_png(plotting.plot_diagnostics(c, tmp_path / "diag.png"))
    assert sorted(f.name for f in tmp_path.iterdir()) == ["curve.png", "diag.png", "plain.png"]


@pytest.mark.parametrize("field", ["fail_mode", *plotting.FIELDS])
def test_synthetic_plot_particles_every_field(tmp_path, field):
    assert _is_png(plotting.plot_particles(synthetic_snapshot(), tmp_path / "f.png", field, DX))


def test_plot_particles_rejects_unknown_field(tmp_path):
    with pytest.raises(ValueError, match="field = 'temperature' is not known: allowed"):
        plotting.plot_particles(synthetic_snapshot(), tmp_path / "f.png", "temperature")
    with pytest.raises(ValueError, match="dx_m = -1.0 is out of range"):
        plotting.plot_particles(synthetic_snapshot(), tmp_path / "f.png", "damage", -1.0)


def test_synthetic_table2_and_helpers(tmp_path):
    snap = synthetic_snapshot(200)
    assert _is_png(plotting.plot_table2(snap, tmp_path / "t2.png"))
    assert plotting.estimate_dx(snap) == pytest.approx(DX, rel=1e-6)
    d_fa = plotting.failure_index(snap)
    assert d_fa.min() >= 0.0 and d_fa.max() <= 1.0
    np.testing.assert_array_equal(d_fa[snap["fail_mode"] == 0], 0.0)


def test_synthetic_animation_gif_and_contact_sheet(tmp_path):
    snaps = [synthetic_snapshot(s) for s in (50, 100, 150, 200)]
    gif = plotting.animate_cracks(snaps, tmp_path / "cracks.gif", max_frames=3)
    data = gif.read_bytes()
    assert data[:6] in (b"GIF89a", b"GIF87a") and len(data) > 2000
    sheet = plotting.animate_cracks(snaps, tmp_path / "cracks.png")
    assert _is_png(sheet)
    with pytest.raises(ValueError, match="snapshots: empty list"):
        plotting.animate_cracks([], tmp_path / "x.gif")


def test_synthetic_plot_run_from_file(tmp_path):
    meta = {"version": "0.1.0", "jax_version": "0.10.1", "dtype": "float32",
            "case": {"meta": {"name": "synthetic"}, "specimen": {"dx_mm": 2.5}},
            "params": {"cohesion_pa": 12e6}}
    snaps = [synthetic_snapshot(s) for s in (100, 200)]
    path = io.write_run(tmp_path / "run.h5", meta, synthetic_curve(), snaps, None)
    paths = plotting.plot_run(io.read_run(path), tmp_path / "fig")
    names = sorted(p.name for p in paths)
    assert names == sorted(["stress_strain.png", "quasi_static.png", "ucs_test.png",
                            "damage_by_mode.png", "damage.png", "von_mises.png", "table2.png",
                            "crack_growth.gif"])
    assert all(p.stat().st_size > 2000 for p in paths)
    assert sorted(p.name for p in (tmp_path / "fig").iterdir()) == names  # no temp files left


def test_plotting_import_does_not_load_pyplot():
    code = "import sys, rocksph_jax.report.figures; print('matplotlib.pyplot' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
