"""The stress-noise measure of benchmarks/convergence.py on synthetic lattice fields (no run).

Lattice 30 x 30 at dx 1 mm, h = 1.3 dx. A uniform sigma_yy has no noise; a particle-scale
checkerboard of amplitude A has an RMS about its kernel-weighted local mean of order A (the
local mean of a checkerboard is a small fraction of A); a lone failed particle is isolated, two
neighbours are not; intact particles within 3 dx of a failed one are left out of the RMS.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tests._benchmarks import load

DX_M = 1e-3
MODEL = SimpleNamespace(h_m=1.3 * DX_M, dx_m=DX_M)
STRESS_PA = 10e6  # axial stress scale of the default case near its peak


C = load("convergence")


def _snap(syy: np.ndarray, failed: tuple[int, ...] = ()) -> dict:
    n = 30
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    pos = np.stack([(i.ravel() + 0.5) * DX_M, (j.ravel() + 0.5) * DX_M], axis=1)
    stress = np.zeros((n * n, 4))
    stress[:, 1] = syy(i.ravel(), j.ravel())
    mode = np.zeros(n * n, np.int32)
    mode[list(failed)] = 1
    return {"positions": pos, "stress": stress, "fail_mode": mode,
            "damage": np.where(mode > 0, 1.0, 0.0), "plastic_strain": np.zeros(n * n)}


def test_uniform_field_has_no_noise_and_no_failed_particle():
    rms, isolated = C._noise(MODEL, _snap(lambda i, j: -STRESS_PA + 0 * i), block=128)
    assert rms < 1e-9 * STRESS_PA / 1e6
    assert isolated == 0


def test_checkerboard_noise_is_of_the_order_of_its_amplitude():
    amp = 1e6
    rms, _ = C._noise(MODEL, _snap(lambda i, j: -STRESS_PA + amp * (-1.0) ** (i + j)), block=128)
    assert 0.5 * amp / 1e6 < rms < 1.5 * amp / 1e6


def test_isolated_failed_particles_are_counted_and_their_region_left_out():
    lone, pair = 15 * 30 + 15, (5 * 30 + 5, 5 * 30 + 6)
    # a large stress spike at the failed particles only: outside 3 dx it must not show in the RMS
    syy = lambda i, j: -STRESS_PA + 50e6 * (((i == 15) & (j == 15)) | ((i == 5) & (j <= 6)  # noqa: E731
                                               & (j >= 5)))
    rms, isolated = C._noise(MODEL, _snap(syy, failed=(lone, *pair)), block=128)
    assert isolated == 1
    assert rms < 1e-9 * STRESS_PA / 1e6


def test_grid_narrowed_and_rows_file_resumed(tmp_path, monkeypatch):
    """--dx/--cfl/--angles pick a part of the full grid; a --rows file is read, not rerun."""
    assert len(C.grid(False)) == 36
    assert C.grid(False, (0.5,), (0.3, 0.15), (45.0,)) == [(0.5, 0.3, 45.0), (0.5, 0.15, 45.0)]
    calls = []

    def fake_run(dx, cfl, ang, sets):
        calls.append((dx, cfl, ang))
        return {"flaw_deg": ang, "dx_mm": dx, "cfl": cfl, "peak_MPa": 10.0 * dx}

    monkeypatch.setattr(C, "run_one", fake_run)
    monkeypatch.setattr(C, "_print", lambda rows: None)
    rows = tmp_path / "rows.jsonl"
    argv = ["--dx", "2,1", "--cfl", "0.3", "--angles", "45", "--rows", str(rows), "--json"]
    assert C.main(argv) == 0
    assert calls == [(2.0, 0.3, 45.0), (1.0, 0.3, 45.0)]
    assert C.main([*argv[:1], "2,1,0.5", *argv[2:]]) == 0  # only dx 0.5 is new
    assert calls[2:] == [(0.5, 0.3, 45.0)]
    assert C.main([*argv, "--set", "numerics.xsph_eps=0"]) == 0  # other --set: rerun
    assert len(calls) == 5 and len(rows.read_text().splitlines()) == 5


def test_crack_init_is_the_first_record_with_a_tensile_failure():
    curve = {"axial_stress_MPa": np.array([0.0, 2.0, 4.0, 6.0]),
             "tensile_failed": np.array([np.nan, 0.0, 3.0, 5.0])}
    assert C._crack_init_mpa(curve) == 4.0
    assert C._crack_init_mpa({**curve, "tensile_failed": np.zeros(4)}) is None
