"""Smooth switches converge to the hard ones in the SPH specimen."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.run import chunks, records
from rocksph_jax.sph import integrate, smooth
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


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_soft_minimum_derivative_is_finite_in_the_softplus_tail(dtype):
    """A smooth switch's tail reaches the subnormal range (softplus(-600) = 1e-261 in float64);
    lo / hi's derivative holds 1 / hi^2, which underflows there: the soft minimum must still
    give finite tangents (it gave NaN for hi = 1e-200 in float64 before `divisible`)."""
    tiny = 1e-200 if dtype == jnp.float64 else 1e-25
    a = jnp.array([0.0, tiny, tiny, 0.5 * tiny, 1.0], dtype)
    b = jnp.array([tiny, tiny, 0.0, tiny, 2.0], dtype)
    one = jnp.ones_like(a)
    val, tan = jax.jit(lambda a, b: jax.jvp(
        lambda a, b: smooth.minimum_nonneg(a, b, 30.0), (a, b), (one, one)))(a, b)
    assert np.all(np.isfinite(np.asarray(tan))), tan
    np.testing.assert_allclose(np.asarray(val), np.minimum(np.asarray(a), np.asarray(b)),
                               rtol=0.03)
    assert not bool(smooth.divisible(jnp.array(tiny, dtype)))
    assert bool(smooth.divisible(jnp.array(1e-9, dtype)))
