"""The ghost platen pass on a band of particles near the platens (`Model.ghost_band`, default)
against the reference pass over every particle (`ghost_band=False`), docs/platens.md."""

import jax
import numpy as np
import pytest

from rocksph_jax import contact, integrate, physics
from rocksph_jax.loading import platen_displacement
from tests import _sph

_sim = jax.jit(integrate.simulate, static_argnums=(0, 3))
FIELDS = ("u", "v", "acc", "xsph_dv", "rho", "sigma", "eps_p", "damage_cbrt")
RECORDS = ("top_force_n_m", "bottom_force_n_m", "top_shear_n_m", "lateral_strain")


def _both(s, n_steps, **changes):
    out = {}
    for band in (True, False):
        model = s.model.replace(ghost_band=band, **changes)
        st = integrate.initial_state(model, s.params, s.particles.X0, s.particles.edge_weight)
        out[band] = _sim(model, s.params, st, n_steps)
    return out


def _assert_same(out, rtol=1e-11):
    (sb, rb), (sf, rf) = out[True], out[False]
    assert not bool(sb.nbrs.overflow) and not bool(sf.nbrs.overflow)
    for f in FIELDS:
        a, b = np.asarray(getattr(sb, f)), np.asarray(getattr(sf, f))
        scale = np.max(np.abs(b)) + 1e-300
        assert np.max(np.abs(a - b)) <= rtol * scale, (f, np.max(np.abs(a - b)) / scale)
    for f in RECORDS:
        a, b = np.asarray(getattr(rb, f)), np.asarray(getattr(rf, f))
        # the net shear reaction is zero by symmetry up to round-off: its scale is the normal one
        ref = rf.top_force_n_m if f == "top_shear_n_m" else b
        scale = np.max(np.abs(np.asarray(ref))) + 1e-300
        assert np.max(np.abs(a - b)) <= rtol * scale, (f, np.max(np.abs(a - b)) / scale)
    np.testing.assert_array_equal(np.asarray(sb.fail_mode), np.asarray(sf.fail_mode))
    return sb, rb


def test_band_matches_the_full_pass_elastic():
    s = _sph.elastic_twin(2.0, "float64")
    _, rec = _assert_same(_both(s, 400))
    assert np.asarray(rec.top_force_n_m)[-1] > 0  # loaded through the ghosts


def test_band_matches_the_full_pass_full_physics():
    """The default case's physics (DP + damage + friction 0.3 + artificial stress + XSPH) on the
    20 x 40 mm intact specimen at dx 2 mm."""
    s = _sph.setup(None, "specimen.width_mm=20", "specimen.height_mm=40", "specimen.dx_mm=2",
                   "flaws=[]", 'numerics.dtype="float64"')
    assert s.model.plasticity and s.model.damage and s.model.friction
    assert s.model.artificial_stress and s.model.xsph
    _assert_same(_both(s, 300))


def test_band_matches_the_full_pass_smooth_with_friction():
    s = _sph.elastic_twin(2.0, "float64", "model.friction=true", "loading.platen_friction=0.3",
                          "model.sharpness=20")
    _assert_same(_both(s, 100))


def test_band_holds_every_particle_with_a_ghost_pair():
    """In a loaded state every row of the full pass with a non-zero weight is in the band, and
    the band leaves out the particles far from both planes."""
    s = _sph.elastic_twin(2.0, "float64")
    model = s.model
    st = integrate.initial_state(model, s.params, s.particles.X0, s.particles.edge_weight)
    st, _ = _sim(model, s.params, st, 400)  # the compile of the first test
    t = st.step.astype(st.u.dtype) * s.params.dt_s

    @jax.jit
    def both(st, t):
        pairs = physics.pair_geometry(model, st.X0, st.u, st.nbrs)
        args = (model, s.params, st.X0, st.u, st.nbrs.idx, st.nbrs.mask, pairs.rx, st.sigma, t)
        return contact.ghost_pairs(*args, band=False), contact.ghost_pairs(*args, band=True)

    full, band = both(st, t)
    active = np.nonzero(np.any(np.asarray(full.w) != 0, axis=1))[0]
    back = np.asarray(band.back)
    m = band.idx.shape[0]
    assert m == contact.ghost_band_capacity(model) and not bool(band.overflow)
    assert active.size > 0 and np.all(back[active] < m)
    inside = np.nonzero(back < m)[0]
    np.testing.assert_array_equal(np.asarray(band.rows)[back[inside]], inside)
    y = np.asarray(st.X0[:, 1] + st.u[:, 1])
    gap = np.minimum(y, model.height_m - float(platen_displacement(
        t, s.params.platen_speed_m_s, s.params.ramp_time_s)) - y)
    assert np.all(gap[inside] < 2 * model.h_m + 0.2 * model.dx_m)
    assert inside.size < 0.7 * s.particles.n  # 3 lattice rows of 10 at each platen: 60 of 200


def test_capacity_from_the_geometry():
    s = _sph.elastic_twin(2.0, "float64")
    assert contact.ghost_band_capacity(s.model) == 104  # 2 x 13 columns x 4 rows
    big = s.model.replace(width_m=0.05, height_m=0.1, dx_m=0.001)
    assert contact.ghost_band_capacity(big) == 504  # of 5000; 300 lie within 2h
    assert contact.ghost_band_capacity(big.replace(ghost_capacity=40)) == 40
    with pytest.raises(ValueError, match="ghost_capacity"):
        s.model.replace(ghost_capacity=0)


def test_band_overflow_sets_the_neighbour_overflow():
    s = _sph.elastic_twin(2.0, "float64")
    small = s.model.replace(ghost_capacity=16)  # 60 particles lie within 2h of a plane
    st = integrate.initial_state(small, s.params, s.particles.X0, s.particles.edge_weight)
    assert not bool(st.nbrs.overflow)
    st, _ = jax.jit(integrate.step, static_argnums=0)(small, s.params, st)
    assert bool(st.nbrs.overflow)
    penalty = s.model.replace(platen_boundary="penalty", ghost_capacity=16)
    st = integrate.initial_state(penalty, s.params, s.particles.X0, s.particles.edge_weight)
    st, _ = jax.jit(integrate.step, static_argnums=0)(penalty, s.params, st)
    assert not bool(st.nbrs.overflow)  # no ghosts, no band
