"""The mixed failure model in the SPH specimen: the paper's 45 deg flaw case (section 5.1) at a
CPU-sized resolution (dx = 2 mm, ~1,240 particles)."""

import numpy as np
import pytest

from rocksph_jax.run import chunks, records
from rocksph_jax.sph import integrate
from tests import _sph

TIP_OFFSET_M = 0.007 * np.array([np.cos(np.pi / 4), np.sin(np.pi / 4)])
CENTRE_M = np.array([0.025, 0.05])


@pytest.fixture(scope="module")
def flaw45():
    s = _sph.setup(None, "specimen.dx_mm=2", "loading.final_strain=0.005",
                   "numerics.record_every=10")
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    out = chunks.run_chunked(s.model, s.params, st, s.n_steps, chunk_steps=250,
                             snapshot_every=250, progress=False)
    return s, out, records.record_to_curve(out.model, out.records)


def test_peak_then_drop_without_nan(flaw45):
    s, out, curve = flaw45
    stress = curve["axial_stress_MPa"]
    assert np.all(out.records.finite)
    ipk = int(np.argmax(stress))
    assert 0 < ipk < len(stress) - 5
    assert stress[-1] < 0.6 * stress[ipk]  # a real stress drop after the peak
    # quasi-static before the peak (after the start-up ramp)
    e = curve["axial_strain"]
    settled = (e > 0.25 * e[ipk]) & (np.arange(len(e)) <= ipk)
    ratio = curve["kinetic_energy"][settled] / curve["external_work"][settled]
    assert ratio.max() < 0.05


def test_tensile_damage_starts_at_the_tips_before_the_peak(flaw45):
    s, out, curve = flaw45
    t_peak = curve["time_s"][int(np.argmax(curve["axial_stress_MPa"]))]
    first = next(sn for sn in out.snapshots if np.any(sn["fail_mode"] > 0))
    assert first["time_s"] < t_peak
    tensile = first["fail_mode"] == 1
    assert tensile.sum() >= first["fail_mode"].astype(bool).sum() / 2  # tension first
    pos = first["positions"][tensile]
    tips = np.stack([CENTRE_M + TIP_OFFSET_M, CENTRE_M - TIP_OFFSET_M])
    d_tip = np.min(np.linalg.norm(pos[:, None, :] - tips[None], axis=-1), axis=1)
    assert np.all(d_tip < 4 * s.model.dx_m)


def _axis_angle_deg(points):
    """Angle from the horizontal of the principal axis of a point cloud (0-90 deg)."""
    w, v = np.linalg.eigh(np.cov((points - points.mean(0)).T))
    return float(np.degrees(np.arctan2(abs(v[1, -1]), abs(v[0, -1]))))


def test_wing_cracks_turn_towards_the_loading_direction(flaw45):
    """Tensile cracks grow from both tips and are steeper than the 45 deg flaw: the principal
    axis of the tensile-failed particles within 20 mm of each tip points near the vertical."""
    s, out, curve = flaw45
    last = out.snapshots[-1]
    pos = last["positions"][last["fail_mode"] == 1]
    for tip in (CENTRE_M + TIP_OFFSET_M, CENTRE_M - TIP_OFFSET_M):
        near = pos[np.linalg.norm(pos - tip, axis=1) < 0.02]
        assert len(near) > 10
        assert np.ptp(near[:, 1]) > 0.01  # grown well beyond the tip
        assert _axis_angle_deg(near) > 60.0
