"""The VTK outputs open in the standard tools: vtk's vtkHDFReader and pyvista read run.h5's
/VTKHDF time series with every step; meshio, pyvista and vtk read every exported .vtu; pyvista
reads the .pvd with every time. Values compared to the snapshot dicts (SI): exact where the
format stores float64 (binary, ascii shortest repr), von Mises against hand values.

One test on a real run: `rocksph run` of a 10 x 20 mm intact specimen, dx 2 mm (50 particles),
to 0.2 % axial strain with 3 snapshots, then `rocksph export`.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import meshio
import numpy as np
import pytest
import pyvista as pv
import vtk
from vtk.util.numpy_support import vtk_to_numpy

from rocksph_jax import cli, io
from tests.test_io import synthetic_curve, synthetic_meta, synthetic_snapshot

FIELDS = {"displacement", "velocity", "stress", "von_mises", "damage", "plastic_strain",
          "fail_mode"}


def _snaps(k: int = 3) -> list[dict]:
    snaps = [synthetic_snapshot(100 * (i + 1), 1e-4 * (i + 1), i) for i in range(k)]
    s = snaps[-1]["stress"]  # hand values of von Mises: uniaxial 30 MPa, pure shear 10 MPa
    s[0], s[1] = [-30e6, 0.0, 0.0, 0.0], [0.0, 0.0, 10e6, 0.0]
    return snaps


def _expected(snap: dict) -> dict[str, np.ndarray]:
    """The VTK point arrays of a snapshot, built here from the snapshot contract."""
    n = len(snap["positions"])
    z = np.zeros((n, 1))
    xx, yy, xy, zz = np.asarray(snap["stress"]).T
    out = {
        "displacement": np.hstack([snap["displacement"], z]),
        "stress": np.column_stack([xx, yy, zz, xy, z[:, 0], z[:, 0]]),  # XX YY ZZ XY YZ XZ
        "damage": snap["damage"], "plastic_strain": snap["plastic_strain"],
        "fail_mode": snap["fail_mode"],
    }
    if "velocity" in snap:
        out["velocity"] = np.hstack([snap["velocity"], z])
    return out


def _check_arrays(get, snap: dict, names=FIELDS) -> None:
    """`get(name)` -> array read back by a tool; every field equal to the snapshot's."""
    for name, want in _expected(snap).items():
        if name in names:
            got = np.asarray(get(name)).reshape(np.shape(want))
            np.testing.assert_array_equal(got, want, err_msg=name)


def _hdf_reader(path: Path) -> vtk.vtkHDFReader:
    r = vtk.vtkHDFReader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    return r


def _hdf_step(r: vtk.vtkHDFReader, step: int):
    r.SetStep(step)
    r.Update()
    return r.GetOutput()


def test_vtkhdf_time_series_vtk_and_pyvista(tmp_path):
    snaps = _snaps()  # two written by write_run, the third appended in place by update_run
    path = io.write_run(tmp_path / "run.h5", synthetic_meta(), synthetic_curve(), snaps[:2],
                        None)
    io.append_snapshot(path, snaps[2])
    r = _hdf_reader(path)
    assert r.GetNumberOfSteps() == 3
    times = r.GetOutputInformation(0).Get(vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    np.testing.assert_array_equal(times, [s["time_s"] for s in snaps])
    for k in (2, 0):
        out = _hdf_step(r, k)
        n = len(snaps[k]["positions"])
        assert out.GetNumberOfPoints() == n and out.GetNumberOfCells() == n
        assert {out.GetCellType(i) for i in range(n)} == {vtk.VTK_VERTEX}
        np.testing.assert_array_equal(vtk_to_numpy(out.GetCells().GetConnectivityArray()),
                                      np.arange(n))
        np.testing.assert_array_equal(vtk_to_numpy(out.GetPoints().GetData())[:, :2],
                                      snaps[k]["positions"])
        pd = out.GetPointData()
        assert {pd.GetArrayName(i) for i in range(pd.GetNumberOfArrays())} == FIELDS
        _check_arrays(lambda name, pd=pd: vtk_to_numpy(pd.GetArray(name)), snaps[k])
        assert vtk_to_numpy(out.GetFieldData().GetArray("Step"))[0] == snaps[k]["step"]
    vm = vtk_to_numpy(_hdf_step(r, 2).GetPointData().GetArray("von_mises"))
    np.testing.assert_allclose(vm[:2], [30e6, np.sqrt(3.0) * 10e6], rtol=0, atol=1.0)  # Pa
    grid = pv.read(path, force_ext=".vtkhdf")
    assert grid.n_points == len(snaps[0]["positions"]) and FIELDS <= set(grid.point_data)
    reader = pv.get_reader(path, force_ext=".vtkhdf")  # pyvista 0.49: no time API, vtk's has
    assert reader.reader.GetNumberOfSteps() == 3
    reader.reader.SetStep(1)
    grid = reader.read()
    assert grid.field_data["Step"][0] == snaps[1]["step"]
    _check_arrays(grid.point_data.__getitem__, snaps[1])


@pytest.mark.parametrize("binary", [True, False])
def test_vtu_pvd_export_meshio_pyvista_vtk(tmp_path, binary):
    snaps = _snaps()
    paths = io.export_vtk({"snapshots": snaps}, tmp_path / "vtk", binary=binary)
    assert [p.name for p in paths] == [f"snapshot_{i:06d}.vtu" for i in range(3)] + [
        "snapshot.pvd"]
    for p, snap in zip(paths[:-1], snaps, strict=True):
        n = len(snap["positions"])
        m = meshio.read(p)
        assert m.points.shape == (n, 3) and [c.type for c in m.cells] == ["vertex"]
        np.testing.assert_array_equal(m.points[:, :2], snap["positions"])
        assert set(m.point_data) == FIELDS
        _check_arrays(m.point_data.__getitem__, snap)
        assert m.field_data["TimeValue"].ravel()[0] == snap["time_s"]
        g = pv.read(p)
        assert g.n_points == n and g.n_cells == n
        _check_arrays(g.point_data.__getitem__, snap)
        x = vtk.vtkXMLUnstructuredGridReader()
        x.SetFileName(str(p))
        x.Update()
        assert x.GetOutput().GetNumberOfPoints() == n
        assert x.GetOutput().GetPointData().GetArray("stress").GetComponentName(3) == "XY"
    series = pv.get_reader(paths[-1])
    np.testing.assert_array_equal(series.time_values, [s["time_s"] for s in snaps])
    series.set_active_time_value(snaps[2]["time_s"])
    _check_arrays(series.read()[0].point_data.__getitem__, snaps[2])


def _as_format_1(path: Path) -> None:
    """Turn a run file into what format 1 wrote: no velocity, /VTKHDF 1.0 of the last snapshot
    (its datasets left out: only the version matters to the writer)."""
    with h5py.File(path, "r+") as f:
        f.attrs["format_version"] = 1
        for g in f["snapshots"].values():
            del g["velocity"]
        del f["VTKHDF"]
        f.create_group("VTKHDF").attrs["Version"] = np.array([1, 0], dtype=np.int64)


def test_format_1_snapshots_without_velocity(tmp_path):
    """Run files of format 1 have no velocity: read_run leaves it out, the VTK outputs carry it
    as NaN for those snapshots (left out when no snapshot has one), an append rebuilds the
    one-step /VTKHDF as the whole series."""
    old = [{k: v for k, v in s.items() if k != "velocity"} for s in _snaps(2)]
    path = io.write_run(tmp_path / "run.h5", synthetic_meta(), synthetic_curve(), old, None)
    with h5py.File(path, "r") as f:
        assert "velocity" not in f["VTKHDF"]["PointData"]
    path = io.write_run(tmp_path / "run.h5", synthetic_meta(), synthetic_curve(), _snaps(2), None)
    _as_format_1(path)
    assert all("velocity" not in s for s in io.read_run(path)["snapshots"])
    m = meshio.read(io.export_vtk(io.read_run(path), tmp_path / "a")[0])
    assert set(m.point_data) == FIELDS - {"velocity"}
    new = synthetic_snapshot(300, 3e-4, 5)
    io.append_snapshot(path, new)
    r = _hdf_reader(path)
    assert r.GetNumberOfSteps() == 3
    v0 = vtk_to_numpy(_hdf_step(r, 0).GetPointData().GetArray("velocity"))
    assert np.isnan(v0).all()
    _check_arrays(lambda name: vtk_to_numpy(_hdf_step(r, 2).GetPointData().GetArray(name)), new)
    paths = io.export_vtk(io.read_run(path), tmp_path / "b")
    assert np.isnan(meshio.read(paths[0]).point_data["velocity"]).all()
    np.testing.assert_array_equal(meshio.read(paths[2]).point_data["velocity"][:, :2],
                                  new["velocity"])
    with pytest.raises(ValueError, match="'velocity' has shape"):
        io.validate_snapshot(new | {"velocity": new["velocity"][:, :1]})


CASE = """\
[meta]
name = "intact_small"
[specimen]
width_mm = 10
height_mm = 20
dx_mm = 2
[loading]
final_strain = 0.002
[numerics]
record_every = 20
chunk_steps = 40  # snapshots are taken at chunk ends: 480 steps in 12 chunks
"""


def test_real_run_series_opens_everywhere(tmp_path):
    (tmp_path / "case.toml").write_text(CASE)
    out = tmp_path / "run"
    assert cli.main(["run", str(tmp_path / "case.toml"), "--out", str(out), "--snapshots", "3",
                     "--no-figures", "--quiet"]) == 0
    run = io.read_run(out / "run.h5")
    snaps = run["snapshots"]
    assert len(snaps) == 3 and all("velocity" in s for s in snaps)
    assert np.abs(snaps[-1]["velocity"]).max() > 0.0  # the top platen moves at 0.2 m/s
    r = _hdf_reader(out / "run.h5")
    assert r.GetNumberOfSteps() == len(snaps)
    times = r.GetOutputInformation(0).Get(vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    np.testing.assert_array_equal(times, [s["time_s"] for s in snaps])
    k = len(snaps) - 1
    pd = _hdf_step(r, k).GetPointData()
    _check_arrays(lambda name: vtk_to_numpy(pd.GetArray(name)), snaps[k])
    assert cli.main(["export", str(out / "run.h5"), "--out", str(tmp_path / "vtk")]) == 0
    vtus = sorted((tmp_path / "vtk").glob("snapshot_*.vtu"))
    assert len(vtus) == len(snaps)
    for p, snap in zip(vtus, snaps, strict=True):
        m = meshio.read(p)
        assert m.points.shape == (50, 3)
        _check_arrays(m.point_data.__getitem__, snap)
        _check_arrays(pv.read(p).point_data.__getitem__, snap)
    series = pv.get_reader(tmp_path / "vtk" / "snapshot.pvd")
    np.testing.assert_array_equal(series.time_values, [s["time_s"] for s in snaps])
