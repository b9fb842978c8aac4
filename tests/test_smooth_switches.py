"""Smooth switches converge to the hard ones in the SPH specimen."""

import numpy as np

from rocksph_jax.run import chunks, records
from rocksph_jax.sph import integrate
from tests import _sph


def test_smooth_switches_converge_to_hard():
    """Curve difference to the hard-switch run shrinks as the sharpness grows."""
    base = [
        "specimen.width_mm=10",
        "specimen.height_mm=20",
        "specimen.dx_mm=1",
        'numerics.dtype="float64"',
        "loading.final_strain=0.006",
        "loading.platen_speed_m_s=1",
        "material.cohesion_MPa=5",
        "flaws=[]",
    ]
    curves = {}
    for sharp in (0, 30, 100, 300):
        s = _sph.setup(None, *base, f"model.sharpness={sharp}")
        st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
        out = chunks.run_chunked(
            s.model, s.params, st, s.n_steps, chunk_steps=s.n_steps, progress=False
        )
        curves[sharp] = records.record_to_curve(out.model, out.records)["axial_stress_MPa"]
    hard = curves[0]
    diffs = [np.sqrt(np.mean((curves[k] - hard) ** 2)) / hard.max() for k in (30, 100, 300)]
    assert diffs[0] > diffs[1] > diffs[2]
    assert diffs[2] < 0.05
