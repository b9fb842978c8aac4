"""Elastic SPH specimen between platens against analytic numbers (docs/verification.md)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.run import chunks, records
from rocksph_jax.sph import integrate
from rocksph_jax.sph.compile_options import jit
from tests import _scales, _sph

K, G, RHO = 3.31e9, 2.5e9, 2410.0
E_PLANE = 4 * G * (K + G / 3) / (K + 4 * G / 3)  # 6.24 GPa
NU = (3 * K - 2 * G) / (2 * (3 * K + G))
C_L = np.sqrt((K + 4 * G / 3) / RHO)  # 1660 m/s


def _run(s, n_steps=None, chunk=None):
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    n = s.n_steps if n_steps is None else n_steps
    out = chunks.run_chunked(s.model, s.params, st, n, chunk_steps=chunk or n, progress=False)
    return out, records.record_to_curve(out.model, out.records)


def _fit(curve, lo=0.3):
    e = curve["axial_strain"]
    sel = (e > lo * e.max()) & (e < 0.999 * e.max())
    slope = np.polyfit(e[sel], curve["axial_stress_MPa"][sel] * 1e6, 1)[0]
    ratio = np.polyfit(e[sel], curve["lateral_strain"][sel], 1)[0]
    return slope, ratio


def test_elastic_frictionless_modulus_and_poisson():
    s = _sph.elastic_twin(1.0, "float32")
    out, curve = _run(s)
    slope, ratio = _fit(curve)
    assert abs(slope / E_PLANE - 1) < 0.03, slope
    assert abs(ratio / (-NU / (1 - NU)) - 1) < 0.05, ratio
    # quasi-static and in equilibrium: top and bottom reactions agree, little kinetic energy
    assert abs(curve["bottom_force_N_per_m"][-1] / curve["top_force_N_per_m"][-1] - 1) < 0.01
    assert curve["kinetic_energy"][-1] < 0.01 * curve["external_work"][-1]
    assert not bool(out.state.nbrs.overflow)


def test_float32_and_float64_curves_agree():
    curves = [_run(_sph.elastic_twin(2.0, dt))[1] for dt in ("float32", "float64")]
    s32, s64 = (c["axial_stress_MPa"] for c in curves)
    scale_mpa = _scales.curve_scales(_sph.elastic_twin(2.0, "float64"))["axial_stress_MPa"]
    assert np.max(np.abs(s32 - s64)) < 0.005 * scale_mpa


def test_chunked_equals_single_call_and_overflow_is_recovered():
    s = _sph.elastic_twin(2.0, "float64")
    n = 400
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    # the chunk loop's compilation (the solver's XLA options), so the two are bitwise equal
    single, rec = jit(integrate.simulate, static_argnums=(0, 3))(s.model, s.params, st, n)
    # chunks of 160, 160 and a shorter last one of 80 steps: ONE compiled step function (at
    # most one new cache entry; none if an earlier test compiled this shape already)
    compiled = chunks._jit_simulate._cache_size()
    chunked = chunks.run_chunked(s.model, s.params, st, n, chunk_steps=160, progress=False)
    assert chunks._jit_simulate._cache_size() <= compiled + 1
    assert chunked.records.top_force_n_m.shape == rec.top_force_n_m.shape
    for a, b in zip(
        jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(chunked.state), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(rec.top_force_n_m), chunked.records.top_force_n_m)
    # deliberately too small neighbour table: detected, enlarged, chunk rerun -> same numbers
    small = s.model.replace(neighbour_capacity=8)
    st8 = integrate.initial_state(small, s.params, s.particles.X0, s.particles.edge_weight)
    assert bool(st8.nbrs.overflow)
    rec8 = chunks.run_chunked(small, s.params, st8, n, chunk_steps=160, progress=False)
    assert rec8.model.neighbour_capacity >= int(st8.nbrs.max_count)
    np.testing.assert_allclose(
        rec8.records.top_force_n_m, chunked.records.top_force_n_m, rtol=1e-10, atol=1e-6
    )


def test_longitudinal_wave_speed():
    """A plane velocity pulse crossing a 100 x 40 mm block (no platens): on the centre line the
    front is in uniaxial strain (free-surface releases trail behind it), so it travels at c_l."""
    s = _sph.setup(
        "intact_elastic_frictionless.toml",
        "specimen.width_mm=100",
        "specimen.height_mm=40",
        "specimen.dx_mm=1",
        'numerics.dtype="float64"',
        "numerics.record_every=1",
    )
    model = s.model.replace(platens=False)
    X0 = s.particles.X0
    v0 = np.zeros_like(X0)
    v0[:, 0] = 0.05 * np.exp(-(((X0[:, 0] - 0.02) / 0.006) ** 2))
    st = integrate.initial_state(model, s.params, X0, s.particles.edge_weight, v0=v0)
    mid = np.abs(X0[:, 1] - 0.0205) < 1e-6
    stations = [
        int(np.nonzero(mid & (np.abs(X0[:, 0] - x) < 1e-6))[0][0]) for x in (0.0405, 0.0805)
    ]
    n = int(np.ceil(45e-6 / float(s.params.dt_s)))

    def body(state, _):
        state, _ = integrate.step(model, s.params, state)
        return state, state.v[jnp.array(stations), 0]

    _, hist = jax.jit(lambda st: jax.lax.scan(body, st, None, length=n))(st)
    hist = np.asarray(hist)
    dt = float(s.params.dt_s)
    peaks = []
    for k in range(2):  # first local maximum above 30 % of the largest (the direct pulse)
        h = hist[:, k]
        above = (h[1:-1] > 0.3 * h.max()) & (h[1:-1] >= h[:-2]) & (h[1:-1] > h[2:])
        i = int(np.nonzero(above)[0][0]) + 1
        a, b, c = hist[i - 1, k], hist[i, k], hist[i + 1, k]
        peaks.append((i + 1 + 0.5 * (a - c) / (a - 2 * b + c)) * dt)  # parabolic refinement
    c = 0.04 / (peaks[1] - peaks[0])
    print(f"measured c_l = {c:.1f} m/s (analytic {C_L:.1f})")
    assert abs(c / C_L - 1) < 0.05, c


@pytest.mark.parametrize("physics", ["full", "central"])
def test_momentum_conservation_without_platens(physics):
    """Linear momentum to round-off with every physics piece; angular momentum to round-off
    for central pair forces (isotropic stress, viscosity). With a deviatoric stress the standard
    SPH solid form is not angular-momentum exact, nor is XSPH (positions move with smoothed
    velocities): that drift is bounded below."""
    extra = ["model.plasticity=true", "model.damage=true", "model.artificial_stress=true"]
    s = _sph.elastic_twin(2.0, "float64", *extra)
    model = s.model.replace(platens=False)
    params = s.params
    rng = np.random.default_rng(0)
    X0 = s.particles.X0
    n = X0.shape[0]
    v0 = rng.normal(0, 0.5, (n, 2))
    sig0 = rng.normal(0, 5e6, (n, 4))
    if physics == "central":
        params = params.replace(shear_modulus_pa=jnp.asarray(1e-20 * K))
        model = model.replace(plasticity=False, damage=False, artificial_stress=False, xsph=False)
        sig0[:, :2] = sig0[:, [3]]  # isotropic
        sig0[:, 2] = 0.0
    st = integrate.initial_state(model, params, X0, s.particles.edge_weight, v0=v0, sigma0=sig0)

    def moments(state):
        m = np.asarray(state.mass_kg_m)
        v, x = np.asarray(state.v), np.asarray(state.positions)
        return m @ v, np.sum(m * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0])), m @ np.abs(v)

    p0, L0, scale = moments(st)
    out, _ = jax.jit(integrate.simulate, static_argnums=(0, 3))(model, params, st, 200)
    p1, L1, _ = moments(out)
    assert np.all(np.abs(p1 - p0) < 1e-12 * scale)
    Lscale = float(np.sum(np.asarray(st.mass_kg_m) * np.abs(v0).sum(1)) * 0.04)
    if physics == "central":
        assert abs(L1 - L0) < 1e-12 * Lscale
    else:
        print("angular momentum drift / scale", abs(L1 - L0) / Lscale)
        assert abs(L1 - L0) < 1e-2 * Lscale
