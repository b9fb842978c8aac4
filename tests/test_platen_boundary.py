"""Mirror (ghost) platen boundary against the penalty's boundary layer (docs/platens.md).

All on the 20 x 40 mm specimen at dx 2 mm (200 particles), float64, so shapes are shared.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.sph import contact, integrate
from rocksph_jax.sph.materials.drucker_prager import plane_strain_ucs
from rocksph_jax.sph.materials.point import uniaxial_plane_strain_point
from tests import _sph

K, G = 3.31e9, 2.5e9
E_PLANE = 4 * G * (K + G / 3) / (K + 4 * G / 3)  # 6.24 GPa
NU = (3 * K - 2 * G) / (2 * (3 * K + G))
_sim = jax.jit(integrate.simulate, static_argnums=(0, 3))


def _elastic(*extra):
    return _sph.elastic_twin(2.0, "float64", *extra)


def _run(s, model, n_steps=None):
    st = integrate.initial_state(model, s.params, s.particles.X0, s.particles.edge_weight)
    return _sim(model, s.params, st, s.n_steps if n_steps is None else n_steps)


def _rows(model, state):
    """sigma_yy (Pa) per lattice row (n_rows, n_columns), columns sorted by x."""
    X = np.asarray(state.X0)
    iy = np.round(X[:, 1] / model.dx_m - 0.5).astype(int)
    ix = np.round(X[:, 0] / model.dx_m - 0.5).astype(int)
    grid = np.zeros((iy.max() + 1, ix.max() + 1))
    grid[iy, ix] = np.asarray(state.sigma)[:, 1]
    return grid


@pytest.fixture(scope="module")
def elastic_runs():
    s = _elastic()
    return s, {b: _run(s, s.model.replace(platen_boundary=b)) for b in ("ghost", "penalty")}


def test_ghost_platen_rows_carry_the_interior_stress(elastic_runs):
    s, runs = elastic_runs
    for bnd, (state, _) in runs.items():
        g = _rows(s.model, state)
        interior = g[g.shape[0] // 4 : 3 * g.shape[0] // 4, 2:-2].mean()
        err_rows = np.abs(g[[0, 1, -2, -1]].mean(axis=1) / interior - 1)
        err_corners = np.abs(g[[0, 0, -1, -1], [0, -1, 0, -1]] / interior - 1)
        print(bnd, "platen rows", err_rows, "corners", err_corners)
        if bnd == "ghost":
            assert np.all(err_rows < 0.01), err_rows
            assert np.all(err_corners < 0.02), err_corners
        else:  # the one-sided kernel of the penalty contact: the problem being fixed
            assert np.all(err_rows[[0, 3]] > 0.15), err_rows


def test_ghost_modulus_poisson_and_equilibrium(elastic_runs):
    s, runs = elastic_runs
    state, rec = runs["ghost"]
    strain = np.asarray(rec.top_disp_m) / s.model.height_m
    stress = np.asarray(rec.top_force_n_m) / s.model.width_m
    sel = (strain > 0.3 * strain.max()) & (strain < 0.999 * strain.max())
    slope = np.polyfit(strain[sel], stress[sel], 1)[0]
    ratio = np.polyfit(strain[sel], np.asarray(rec.lateral_strain)[sel], 1)[0]
    # 5 % at dx 2 mm on a 20 mm width (lateral free-surface deficit ~0.9 dx / width, see
    # docs/platens.md); tests/test_sph_elastic.py holds 3 % at dx 1 mm.
    assert abs(slope / E_PLANE - 1) < 0.05, slope
    assert abs(ratio / (NU / (1 - NU)) - 1) < 0.05, ratio  # lateral tension + vs axial comp. +
    top, bottom = np.asarray(rec.top_force_n_m), np.asarray(rec.bottom_force_n_m)
    assert abs(bottom[-1] / top[-1] - 1) < 0.01
    assert np.all(top >= 0) and np.all(bottom >= 0)
    # the contact rows sit at the stand-off shortened with the material, d0 (1 - eps_yy); the
    # penalty backstop (at d0 / 2) stays idle
    y = np.asarray(state.positions)[:, 1]
    dx = s.model.dx_m
    assert y.min() > 0.4 * dx and y.min() < 0.5 * dx


def test_intact_drucker_prager_peak_matches_the_material_point():
    """Frictionless intact specimen with DP softening: the SPH peak and the residual follow the
    homogeneous plane-strain material point (no platen boundary layer deciding the strength)."""
    s = _sph.setup(
        None,
        "flaws=[]",
        "specimen.width_mm=20",
        "specimen.height_mm=40",
        "specimen.dx_mm=2",
        'numerics.dtype="float64"',
        "model.friction=false",
        "model.artificial_stress=false",  # it adds ~1.5 MPa lateral tension (docs/platens.md)
        "loading.platen_friction=0",
        "material.weibull_log10_k=22",
        "loading.final_strain=0.014",
    )
    _, rec = _run(s, s.model)
    strain = np.asarray(rec.top_disp_m) / s.model.height_m
    stress = np.asarray(rec.top_force_n_m) / s.model.width_m
    assert bool(np.all(rec.finite))
    rate = -float(s.params.platen_speed_m_s) / s.model.height_m
    n = int(0.014 / -rate / float(s.params.dt_s))
    pt = uniaxial_plane_strain_point(s.model, s.params, rate, n, s.params.dt_s)
    p_stress = -np.asarray(pt["axial_stress_pa"])
    p_strain = -np.asarray(pt["axial_strain"])
    k, kp = int(np.argmax(stress)), int(np.argmax(p_stress))
    print("peak SPH", stress[k] / 1e6, "at", strain[k], "point", p_stress[kp] / 1e6, p_strain[kp])
    assert abs(stress[k] / p_stress[kp] - 1) < 0.06  # penalty contact: -20 %
    assert abs(strain[k] / p_strain[kp] - 1) < 0.05
    residual = float(plane_strain_ucs(s.params, s.params.residual_cohesion_pa))
    assert abs(stress[-1] / residual - 1) < 0.1, stress[-1]


def test_contact_releases_without_tension(monkeypatch):
    """Push the specimen, bring the platen back and pull it away: no tensile reaction, and the
    specimen is left behind (the ghosts switch off with the compressive contact)."""
    s = _elastic()
    model = s.model.replace(record_every=8)  # its own compile: the kinematics are patched
    H = model.height_m
    D, T = 0.004 * H, 0.6e-3

    def disp(t, speed, ramp):  # push to D and back to 0 at rest at T, then away to -3 D
        return jnp.where(t < T, D, -3 * D) * jnp.sin(jnp.pi * t / T) ** 2

    def vel(t, speed, ramp):
        return jnp.where(t < T, D, -3 * D) * jnp.pi / T * jnp.sin(2 * jnp.pi * t / T)

    for mod in (contact, integrate):
        monkeypatch.setattr(mod, "platen_displacement", disp)
        monkeypatch.setattr(mod, "platen_velocity", vel)
    n = 8 * math.ceil(1.5 * T / float(s.params.dt_s) / 8)
    st = integrate.initial_state(model, s.params, s.particles.X0, s.particles.edge_weight)
    state, rec = jax.jit(lambda st: integrate.simulate(model, s.params, st, n))(st)
    t = np.asarray(rec.time_s)
    top, bottom = np.asarray(rec.top_force_n_m), np.asarray(rec.bottom_force_n_m)
    peak = top.max()
    assert peak / model.width_m > 20e6  # it was pushed (E' * 0.004 = 25 MPa)
    after = t > 1.05 * T
    assert top[after].min() > -0.005 * peak and bottom[after].min() > -0.005 * peak
    assert np.all(top[t > 1.3 * T] == 0.0)  # the platen has gone: no force at a distance
    X = np.asarray(state.X0)
    lift = np.asarray(state.u)[X[:, 1] > H - model.dx_m, 1]
    assert lift.max() < 0.5 * D  # not dragged up to the platen (at +3 D)
    assert bool(np.all(rec.finite))


def test_ghost_gradients_are_finite_and_match_finite_differences():
    """Smooth model with friction: d(top reaction)/d(shear modulus, platen friction)."""
    s = _elastic("model.friction=true", "loading.platen_friction=0.3", "model.sharpness=20")
    model = s.model
    st = integrate.initial_state(model, s.params, s.particles.X0, s.particles.edge_weight)
    n = 300

    def f(x):
        p = s.params.replace(shear_modulus_pa=x[0] * G, platen_friction=x[1])
        _, rec = integrate.simulate(model, p, st, n)
        return rec.top_force_n_m[-1] / model.width_m / 1e6

    x0 = jnp.array([1.0, 0.3])
    g = np.asarray(jax.jit(jax.grad(f))(x0))
    assert np.all(np.isfinite(g))
    fj = jax.jit(f)
    # small steps: the viscosity's approaching-pair switch and the neighbour rebuild are hard
    for i, h, rtol in ((0, 1e-5, 2e-3), (1, 1e-4, 0.1)):
        e = jnp.zeros(2).at[i].set(h)
        fd = float((fj(x0 + e) - fj(x0 - e)) / (2 * h))
        assert abs(g[i] - fd) <= rtol * abs(fd), (i, g[i], fd)
