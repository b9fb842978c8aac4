"""Coulomb friction at the platens (contact.py `_friction`): sliding at mu |f_n|, sticking below
it, and independent of the time step.

The sliding block: an elastic 20 x 40 mm block (dx 2 mm, float64) held between the platens by a
uniform pre-stress sigma_yy = -p (an equilibrium of the mirror boundary) slides sideways at v0.
Friction is the only horizontal external force, so the block's momentum falls at
mu (N_top + N_bottom) while every contact particle slides: the Coulomb deceleration
mu g with g = N / M (N the measured normal reactions, M the block's mass per unit thickness).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.sph import contact, integrate
from tests import _sph

P_PA = 1.0e6  # pre-stress (compressive), Pa
MU = 0.3
_sim = jax.jit(integrate.simulate, static_argnums=(0, 3))


def _block(boundary: str = "ghost", mu: float = MU):
    s = _sph.elastic_twin(2.0, "float64", "model.friction=true",
                          f"loading.platen_friction={mu}", "loading.platen_speed_m_s=1e-9",
                          "numerics.record_every=10")
    return s, s.model.replace(platen_boundary=boundary)


def _slide(boundary: str, dt_factor: float, v0_m_s: float, time_s: float, mu: float = MU):
    """Momentum per mass (m/s) at 0 and after time_s, and the mean records."""
    s, model = _block(boundary, mu)
    params = s.params.replace(dt_s=s.params.dt_s * dt_factor)
    n = s.particles.X0.shape[0]
    sigma0 = np.zeros((n, 4))
    sigma0[:, 1] = -P_PA
    v0 = np.zeros((n, 2))
    v0[:, 0] = v0_m_s
    st = integrate.initial_state(model, params, s.particles.X0, s.particles.edge_weight,
                                 v0=v0, sigma0=sigma0)
    steps = model.record_every * int(round(time_s / float(params.dt_s) / model.record_every))
    final, rec = _sim(model, params, st, steps)
    mass = np.asarray(st.mass_kg_m)
    vbar = float(np.sum(mass * np.asarray(final.v[:, 0])) / mass.sum())
    t = steps * float(params.dt_s)
    return vbar, t, mass.sum(), rec, final, st


@pytest.mark.parametrize("boundary", ["ghost", "penalty"])
def test_sliding_block_decelerates_at_mu_g_whatever_dt(boundary):
    decel = {}
    for factor in (1.0, 0.5):
        vbar, t, m_tot, rec, _, _ = _slide(boundary, factor, 1.0, 60e-6)
        normal = float(np.mean(np.asarray(rec.top_force_n_m) + np.asarray(rec.bottom_force_n_m)))
        g = normal / m_tot  # normal reaction per unit mass, m/s^2
        assert 0.9 < normal / (2 * P_PA * 0.02) < 1.1  # the block is held at ~p on its width
        a = (1.0 - vbar) / t
        assert vbar > 0.5  # still sliding at the end
        assert abs(a / (MU * g) - 1) < 0.02, (boundary, factor, a, MU * g)
        # the top platen's tangential reaction is mu times its normal one, at every record
        top_n, top_t = np.asarray(rec.top_force_n_m), np.asarray(rec.top_shear_n_m)
        np.testing.assert_allclose(top_t, MU * top_n, rtol=0.02)
        decel[factor] = a
    assert abs(decel[0.5] / decel[1.0] - 1) < 0.02, decel


def test_block_below_the_friction_bound_sticks():
    """A small sideways velocity (its stopping force in one step far below mu |f_n|): the contact
    rows stop in the first step and stay, while the interior sways."""
    v0 = 0.01
    _, _, _, _, final, st = _slide("ghost", 1.0, v0, 20e-6, mu=2.0)
    s, _ = _block("ghost", 2.0)
    y = np.asarray(st.X0[:, 1])
    rows = (y < s.model.dx_m) | (y > s.model.height_m - s.model.dx_m)  # the contact rows
    u = np.asarray(final.u[:, 0])
    dt = float(s.params.dt_s)
    assert np.max(np.abs(u[rows])) < 1.5 * v0 * dt  # moved in the first step only
    assert np.max(np.abs(u[~rows])) > 20 * v0 * dt  # the interior did move


def _one_particle(v_x: float, f_other: float, dt_factor: float):
    """Friction force (N/m) and normal force (N/m) on one particle pressed into the bottom
    platen (penalty boundary) with slip velocity v_x and other tangential force f_other."""
    s, model = _block("penalty")
    params = s.params.replace(dt_s=s.params.dt_s * dt_factor)
    pos = jnp.array([[0.01, 0.5 * model.dx_m - 1e-6]])
    v = jnp.array([[v_x, 0.0]])
    mass = jnp.array([2410.0 * model.dx_m**2])
    other = jnp.array([[f_other, 0.0]])
    pf = contact.platen_forces(model, params, pos, v, mass, jnp.zeros(()), other_force=other)
    return float(pf.force[0, 0]), float(pf.force[0, 1]), float(mass[0]), float(params.dt_s)


@pytest.mark.parametrize("dt_factor", [1.0, 0.5])
def test_single_particle_sticks_below_and_slides_at_the_bound(dt_factor):
    _, fn, m, dt = _one_particle(0.0, 0.0, dt_factor)
    bound = MU * fn
    # at rest, pushed sideways below the bound: the friction balances the push exactly
    ft, _, _, _ = _one_particle(0.0, 0.5 * bound, dt_factor)
    assert ft == pytest.approx(-0.5 * bound, rel=1e-9)
    # pushed above the bound: it slides, friction at the bound
    ft, _, _, _ = _one_particle(0.0, 2.0 * bound, dt_factor)
    assert ft == pytest.approx(-bound, rel=1e-9)
    # moving slowly (stopping it takes less than the bound over a step): stopped this step
    v_small = 0.5 * bound * dt / m
    ft, _, _, _ = _one_particle(v_small, 0.0, dt_factor)
    assert ft == pytest.approx(-m * v_small / dt, rel=1e-9)
    # moving fast: decelerated at the bound, against the slip
    ft, _, _, _ = _one_particle(-4.0 * bound * dt / m, 0.0, dt_factor)
    assert ft == pytest.approx(bound, rel=1e-9)
