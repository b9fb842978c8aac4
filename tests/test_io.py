"""Tests of rocksph_jax.io on synthetic data (no solver run): CSV and HDF5 round trips, atomic
writes, the experimental-curve reader and its error messages (VTK outputs: test_vtk_series)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from rocksph_jax import io
from rocksph_jax.io import curves as io_curves

DX = 2.5e-3  # m


def synthetic_snapshot(step: int = 100, t: float = 1e-4, seed: int = 0) -> dict:
    """800-particle 50 x 100 mm lattice minus a 14 x 2 mm slot, with made-up fields."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(20) * DX + DX / 2, np.arange(40) * DX + DX / 2)
    X0 = np.column_stack([x.ravel(), y.ravel()])
    keep = ~((np.abs(X0[:, 0] - 0.025) < 0.007) & (np.abs(X0[:, 1] - 0.05) < 0.001 + DX / 2))
    X0 = X0[keep]
    n = len(X0)
    u = np.column_stack([2e-4 * (X0[:, 0] - 0.025), -1e-3 * X0[:, 1]]) * (step / 100)
    stress = rng.normal(0.0, 1e6, (n, 4))
    stress[:, 1] -= 30e6
    v = u * (0.2 / 0.1) + rng.normal(0.0, 1e-3, (n, 2))  # m/s
    return {
        "step": step, "time_s": t, "positions": X0 + u, "displacement": u, "velocity": v,
        "stress": stress,
        "damage": rng.uniform(0, 1, n) ** 4, "plastic_strain": rng.uniform(0, 1e-3, n),
        "fail_mode": rng.integers(0, 3, n).astype(np.int32),
    }


def synthetic_curve(n: int = 50) -> dict:
    e = np.linspace(0.0, 0.012, n)
    s = 6240.0 * e * np.exp(-((e / 0.009) ** 4))
    return {
        "axial_strain": e, "axial_stress_MPa": s, "lateral_strain": -0.247 * e,
        "time_s": e * 0.1 / 0.2, "top_force_N_per_m": s * 1e6 * 0.05,
        "bottom_force_N_per_m": s * 1e6 * 0.05 * 0.99, "kinetic_energy": 1e-3 * e,
        "external_work": 0.5 * s * 1e6 * e * 0.05 * 0.1,
    }


def synthetic_meta() -> dict:
    return {
        "version": "0.1.0", "jax_version": "0.10.1", "dtype": "float32",
        "case": {"name": "synthetic", "specimen": {"width_mm": 50.0, "height_mm": 100.0},
                 "flaws": [{"length_mm": 14.0, "angle_deg": 45.0}, {"length_mm": 10.0,
                            "angle_deg": 30.0}], "numerics": {"dtype": "float32", "cfl": 0.3}},
        "params": {"cohesion_pa": 12e6, "friction_angle_rad": np.deg2rad(35.0),
                   "platen_speed_m_s": 0.2, "weibull_m": 8.0, "weibull_log10_k": 30.0},
    }


def test_synthetic_csv_round_trip_and_header(tmp_path):
    path = io.write_curve_csv(tmp_path / "stress_strain.csv", synthetic_curve(), synthetic_meta())
    back = io.read_curve_csv(path)
    for c, a in synthetic_curve().items():
        np.testing.assert_array_equal(back[c], a)  # exact: shortest round-trip repr
    text = path.read_text()
    header = "\n".join(ln for ln in text.splitlines() if ln.startswith("#"))
    assert "compression positive" in header and "widening" in header
    for c in io.CURVE_COLUMNS:
        assert f"#   {c}: {io.CURVE_UNITS[c]}" in header
    assert "version: 0.1.0" in header and "jax_version: 0.10.1" in header
    assert "dtype: float32" in header
    assert "cohesion_pa = 12000000.0 Pa  (12 MPa)" in header
    assert "friction_angle_rad = " in header and "(35 deg)" in header
    assert "weibull_log10_k = 30.0 log10(m^-3)" in header and "weibull_m = 8.0 1" in header
    assert [ln for ln in text.splitlines() if not ln.startswith("#")][0] == ",".join(
        io.CURVE_COLUMNS)


def test_synthetic_csv_rejects_bad_curves(tmp_path):
    bad = synthetic_curve()
    del bad["kinetic_energy"]
    with pytest.raises(ValueError, match="missing \\['kinetic_energy'\\]"):
        io.write_curve_csv(tmp_path / "a.csv", bad, synthetic_meta())
    bad = synthetic_curve() | {"time_s": np.zeros(3)}
    with pytest.raises(ValueError, match="curve\\['time_s'\\] has shape \\(3,\\)"):
        io.write_curve_csv(tmp_path / "a.csv", bad, synthetic_meta())
    with pytest.raises(ValueError, match="meta: missing key"):
        io.write_curve_csv(tmp_path / "a.csv", synthetic_curve(), {"version": "x"})
    assert not list(tmp_path.iterdir())


def test_synthetic_hdf5_round_trip(tmp_path):
    snaps = [synthetic_snapshot(100, 1e-4, 0), synthetic_snapshot(200, 2e-4, 1)]
    restart = {"u": snaps[1]["displacement"].astype(np.float32), "step": np.int32(200),
               "nbr_idx": np.arange(12, dtype=np.int32).reshape(3, 4), "flag": np.bool_(True)}
    path = io.write_run(tmp_path / "run.h5", synthetic_meta(), synthetic_curve(), snaps, restart)
    run = io.read_run(path)
    assert run["meta"]["case"] == synthetic_meta()["case"]
    assert run["meta"]["params"] == pytest.approx(synthetic_meta()["params"])
    assert run["meta"]["version"] == "0.1.0" and run["meta"]["dtype"] == "float32"
    for c, a in synthetic_curve().items():
        np.testing.assert_array_equal(run["curve"][c], a)
    assert len(run["snapshots"]) == 2
    for got, want in zip(run["snapshots"], snaps, strict=True):
        assert got["step"] == want["step"] and got["time_s"] == want["time_s"]
        for k in io.SNAPSHOT_ARRAYS:
            np.testing.assert_array_equal(got[k], want[k])
    for k, a in restart.items():
        assert run["restart"][k].dtype == np.asarray(a).dtype
        np.testing.assert_array_equal(run["restart"][k], a)
    prov = run["provenance"]
    assert {"version", "jax_version", "dtype", "date", "host"} <= set(prov)
    with h5py.File(path) as f:
        assert f["config"]["flaws"]["0001"].attrs["angle_deg"] == 30.0
        assert f["config"]["specimen"].attrs["width_mm"] == 50.0
        assert f["params"]["cohesion_pa"].attrs["unit"] == "Pa"
        assert f.attrs["format_version"] == 2
        g = f["VTKHDF"]
        assert g.attrs["Type"] == b"UnstructuredGrid" and list(g.attrs["Version"]) == [2, 0]
        n0, n1 = (len(s["positions"]) for s in snaps)
        assert g["Points"].shape == (n0 + n1, 3) and g["Offsets"].shape == (n0 + n1 + 2,)
        assert g["Steps"].attrs["NSteps"] == 2
        np.testing.assert_array_equal(g["Steps"]["Values"][()], [1e-4, 2e-4])
        np.testing.assert_array_equal(g["Steps"]["PointOffsets"][()], [0, n0])
        np.testing.assert_array_equal(g["PointData"]["damage"][n0:], snaps[1]["damage"])
        np.testing.assert_array_equal(g["FieldData"]["Step"][()], [100, 200])


def test_synthetic_update_run_appends_and_replaces(tmp_path):
    path = io.write_run(tmp_path / "run.h5", synthetic_meta(), synthetic_curve(10),
                        [synthetic_snapshot(100)], None)
    assert io.read_run(path)["restart"] is None
    io.append_snapshot(path, synthetic_snapshot(300, 3e-4), restart={"x": np.ones(3)})
    io.update_run(path, curve=synthetic_curve(20))
    run = io.read_run(path)
    assert [s["step"] for s in run["snapshots"]] == [100, 300]
    assert len(run["curve"]["axial_strain"]) == 20
    np.testing.assert_array_equal(run["restart"]["x"], np.ones(3))
    with h5py.File(path) as f:  # the VTKHDF time series grew by the appended step
        np.testing.assert_array_equal(f["VTKHDF"]["FieldData"]["Step"][()], [100, 300])
        np.testing.assert_array_equal(f["VTKHDF"]["Steps"]["Values"][()], [1e-4, 3e-4])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5"]


def test_synthetic_atomic_write_keeps_old_file_on_failure(tmp_path, monkeypatch):
    path = io.write_run(tmp_path / "run.h5", synthetic_meta(), synthetic_curve(),
                        [synthetic_snapshot()], None)
    before = path.read_bytes()
    meta = synthetic_meta()
    meta["case"]["bad"] = object()  # fails in the TOML writer, after /curve has been written
    with pytest.raises(TypeError):
        io.write_run(path, meta, synthetic_curve(), [synthetic_snapshot()], None)
    assert path.read_bytes() == before
    bad = synthetic_snapshot() | {"fail_mode": np.full(len(synthetic_snapshot()["damage"]), 7)}
    with pytest.raises(ValueError, match="fail_mode\\[0\\] = 7 is out of range"):
        io.append_snapshot(path, bad)  # fails inside the copy-edit-rename
    assert path.read_bytes() == before
    csv = io.write_curve_csv(tmp_path / "c.csv", synthetic_curve(), synthetic_meta())
    text = csv.read_text()

    def boom(params):
        raise RuntimeError("disk full (simulated)")

    monkeypatch.setattr(io_curves, "_param_lines", boom)  # fails after the first header lines
    with pytest.raises(RuntimeError, match="simulated"):
        io.write_curve_csv(csv, synthetic_curve(), synthetic_meta())
    assert csv.read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.csv", "run.h5"]


def test_synthetic_snapshot_validation_names_field():
    snap = synthetic_snapshot()
    with pytest.raises(ValueError, match="'stress' has shape"):
        io.validate_snapshot(snap | {"stress": snap["stress"][:, :3]})
    with pytest.raises(ValueError, match="missing key"):
        io.validate_snapshot({k: v for k, v in snap.items() if k != "damage"})
    with pytest.raises(ValueError, match="restart key"):
        io.write_run("unused.h5", synthetic_meta(), synthetic_curve(), [], {"a/b": np.ones(2)})


def test_read_run_rejects_foreign_file(tmp_path):
    with h5py.File(tmp_path / "x.h5", "w") as f:
        f["a"] = 1
    with pytest.raises(ValueError, match="not a rocksph_jax run file"):
        io.read_run(tmp_path / "x.h5")


# ----------------------------------------------------------------------------- lab curves
def _write(tmp_path, text, name="exp.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_experimental_named_header_fraction(tmp_path):
    p = _write(tmp_path, "# digitised\naxial_strain,axial_stress_MPa\n0,0\n0.001,6\n0.002,11\n")
    e, s = io.read_experimental_curve(p)
    np.testing.assert_allclose(e, [0, 0.001, 0.002])
    np.testing.assert_allclose(s, [0, 6, 11])


def test_experimental_percent_and_named_columns_any_order(tmp_path):
    p = _write(tmp_path, "axial_stress_MPa,axial_strain\n0,0\n6,0.1\n11,0.2\n")
    e, s = io.read_experimental_curve(p, strain_unit="percent")
    np.testing.assert_allclose(e, [0, 0.001, 0.002])
    np.testing.assert_allclose(s, [0, 6, 11])


@pytest.mark.parametrize("text", [
    "0,0\n0.1,6.5\n0.2,12.25\n0.3,15\n",  # WebPlotDigitizer: no header
    "X,Y\n0,0\n0.1,6.5\n0.2,12.25\n0.3,15\n",  # WebPlotDigitizer with header
    "0;0\n0,1;6,5\n0,2;12,25\n0,3;15\n",  # semicolon, decimal comma
    "\ufeffstrain;stress\n0;0\n0.1;6.5\n0.2;12.25\n0.3;15\n",  # BOM, semicolon
    "0 0\n0.1 6.5\n\n0.2\t12.25\n0.3 15\n",  # whitespace
])
def test_experimental_webplotdigitizer_variants(tmp_path, text):
    e, s = io.read_experimental_curve(_write(tmp_path, text), "percent")
    np.testing.assert_allclose(e, [0, 0.001, 0.002, 0.003])
    np.testing.assert_allclose(s, [0, 6.5, 12.25, 15])


@pytest.mark.parametrize("text, pattern", [
    ("", "no data rows"),
    ("# only a comment\n", "no data rows"),
    ("0\n0.1\n0.2\n", "line 1 has 1 column"),
    ("0,0\n0.1,abc\n0.2,3\n", "line 2, column 'axial_stress_MPa': cannot read 'abc'"),
    ("0,0\nfoo,1\n0.2,3\n", "line 2, column 'axial_strain': cannot read 'foo'"),
    ("0,0\n0.1,nan\n0.2,3\n", "line 2, column 'axial_stress_MPa': 'nan' is not finite"),
    ("0,0\n0.2,5\n0.1,6\n", "non-monotone strain at line 3"),
    ("0,0\n0.1,-5\n0.2,-9\n", "line 2, column 'axial_stress_MPa' = -5.0 is negative;"
     " curves are compression positive"),
    ("0,0\n0.1,5\n", "1 data row|2 data row"),
    ("0,0,1\n0.1,5,1\n0.2,6,1\n", "line 1 has 3 columns"),
])
def test_experimental_bad_files_raise_clear_errors(tmp_path, text, pattern):
    p = _write(tmp_path, text)
    with pytest.raises(ValueError, match=pattern) as info:
        io.read_experimental_curve(p, "percent")
    assert str(p) in str(info.value)


def test_experimental_bad_unit_and_percent_warning(tmp_path):
    p = _write(tmp_path, "0,0\n0.5,6\n1.0,11\n")
    with pytest.raises(ValueError, match="strain_unit = 'permille'"):
        io.read_experimental_curve(p, "permille")
    with pytest.warns(UserWarning, match="strain_unit='percent'"):
        io.read_experimental_curve(p, "fraction")


def test_experimental_reads_the_projects_own_curve_csv(tmp_path):
    """A run / study point `stress_strain.csv` (8 named columns, axial_strain and
    axial_stress_MPa first) is a valid `--curve`: the named header picks the columns."""
    path = io.write_curve_csv(tmp_path / "stress_strain.csv", synthetic_curve(), synthetic_meta())
    e, s = io.read_experimental_curve(path)
    np.testing.assert_array_equal(e, synthetic_curve()["axial_strain"])
    np.testing.assert_array_equal(s, synthetic_curve()["axial_stress_MPa"])
    # the same columns named in another order still pick by name
    p = _write(tmp_path, "lateral_strain,axial_stress_MPa,axial_strain\n0,0,0\n-1,6,0.1\n"
               "-2,11,0.2\n")
    e, s = io.read_experimental_curve(p, "percent")
    np.testing.assert_allclose(e, [0, 0.001, 0.002])
    np.testing.assert_allclose(s, [0, 6, 11])
