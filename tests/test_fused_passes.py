"""The fused pair passes (`sph.fused`, `sph.pairsum`) equal the separate ones of `sph.physics`.

* `pair_sums`: row sums of several planes in one pass, in value, forward and reverse
  derivatives (against finite differences in float64) and under vmap;
* `fused.kinematics` / `fused.momentum` on a loaded state of a small flawed specimen (ghost
  rows in contact, XSPH, artificial stress): equal to `physics.velocity_gradient`,
  `density_rate`, `acceleration`, `ghost_acceleration` and `xsph_correction` to 1e-12 of each
  quantity's physical scale (float64);
* the recorded curve of a short run with the fused passes equals the curve of the step built
  from the separate passes to 1e-12 of the cohesion (float64).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from rocksph_jax.sph import fused, integrate, physics
from rocksph_jax.sph.pairsum import pair_sums
from tests import _sph

RTOL = 1e-12
# 20 x 40 mm, dx 2 mm, one 10 x 2.5 mm flaw at 45 deg, fast platen: loaded within 200 steps
SMALL = ["specimen.width_mm=20", "specimen.height_mm=40", "specimen.dx_mm=2",
         "flaws.0.length_mm=10", "flaws.0.width_mm=2.5", "flaws.0.centre_mm=[10.0,20.0]",
         "loading.platen_speed_m_s=2.0", 'numerics.dtype="float64"', "numerics.record_every=20"]
STEPS = 200


def test_pair_sums_values_derivatives_and_vmap():
    rng = np.random.default_rng(3)
    a, b = (jnp.asarray(rng.normal(size=(7, 5))) for _ in range(2))
    s = pair_sums(a, b, a * b)
    for got, want in zip(s, (a, b, a * b), strict=True):
        np.testing.assert_allclose(got, np.sum(np.asarray(want), axis=1), rtol=1e-14)

    def f(th):
        s = pair_sums(jnp.sin(th[0] * a), th[1] ** 2 * b, a * 0.0 + th[0] * th[1])
        return jnp.stack(s) * jnp.cos(th[:1])

    check_grads(f, (jnp.asarray([0.7, -1.3]),), order=1, modes=("fwd", "rev"))
    batch = jnp.stack([a, b], axis=1)  # vmap over a middle axis, one unbatched plane
    got = jax.vmap(lambda x: pair_sums(x, a), in_axes=1, out_axes=1)(batch)
    np.testing.assert_allclose(got[0], np.sum(np.asarray(batch), axis=-1), rtol=1e-14)
    for member in range(2):  # the unbatched plane's sum, broadcast over the members
        np.testing.assert_allclose(got[1][:, member], np.sum(np.asarray(a), axis=1), rtol=1e-14)
    with pytest.raises(ValueError, match="share shape"):
        pair_sums(jnp.ones((3, 2)), jnp.ones((3, 3)))


def _separate_kinematics(pairs, v, mass, rho, corrected=True, ghosts=None):
    return (physics.velocity_gradient(pairs, v, mass, rho, corrected, ghosts),
            physics.density_rate(pairs, v, mass, ghosts))


def _separate_momentum(model, params, pairs, v, rho, mass, sigma_eff, as_weight=None,
                       xsph_eps=None, ghosts=None):
    acc = physics.acceleration(model, params, pairs, v, rho, mass, sigma_eff, as_weight)
    acc_g = dv = None
    if ghosts is not None:
        acc_g = physics.ghost_acceleration(model, params, ghosts, v, rho, mass, sigma_eff,
                                           as_weight)
    if xsph_eps is not None:
        dv = physics.xsph_correction(pairs, v, rho, mass, xsph_eps, ghosts)
    return acc, acc_g, dv


def _run(s, steps, monkeypatch=None):
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    if monkeypatch is not None:
        monkeypatch.setattr(fused, "kinematics", _separate_kinematics)
        monkeypatch.setattr(fused, "momentum", _separate_momentum)
    # a fresh jit per call: the step is traced with the passes patched in (or not)
    return jax.jit(lambda p, x: integrate.simulate(s.model, p, x, steps))(s.params, st)


@pytest.fixture(scope="module")
def loaded():
    """The small case, its state and record after STEPS steps with the fused passes."""
    s = _sph.setup("single_flaw_45deg.toml", *SMALL)
    st, rec = _run(s, STEPS)
    return s, st, rec


def _both(model, params, st):
    """The pass results {name: (fused, separate)} at the state st (one jitted call)."""
    pairs = physics.pair_geometry(model, st.X0, st.u, st.nbrs)
    t = st.step * params.dt_s
    ghosts = integrate._ghosts(model, params, st.X0, st.u, st.nbrs, pairs, st.sigma, t)
    mass, rho, v = st.mass_kg_m, st.rho, st.v
    as_w = physics.artificial_stress_weight(model, params, st.sigma, st.damage_cbrt)
    args = (model, params, pairs, v, rho, mass, st.sigma, as_w, params.xsph_eps, ghosts)
    out = {"gate": ghosts.gate}
    for tag, kin, mom in (("fused", fused.kinematics, fused.momentum),
                          ("separate", _separate_kinematics, _separate_momentum)):
        out[tag] = dict(zip(("grad_v", "drho_dt", "acc", "acc_ghost", "xsph_dv"),
                            (*kin(pairs, v, mass, rho, True, ghosts), *mom(*args)), strict=True))
    return out


def test_fused_passes_equal_separate_passes_on_a_loaded_state(loaded):
    s, st, _ = loaded
    model, params = s.model, s.params
    out = jax.jit(_both, static_argnums=0)(model, params, st)
    assert float(jnp.max(out["gate"])) > 0.5  # the ghost rows are in contact
    assert float(jnp.min(st.sigma[:, 1])) < -0.1 * float(params.cohesion_pa)  # loaded
    speed, dx = float(params.platen_speed_m_s), model.dx_m
    rho0, c0 = float(params.density_kg_m3), float(params.cohesion_pa)
    scales = {"grad_v": speed / dx, "drho_dt": rho0 * speed / dx, "acc": c0 / (rho0 * dx),
              "acc_ghost": c0 / (rho0 * dx), "xsph_dv": float(params.xsph_eps) * speed}
    for name, scale in scales.items():
        got, want = out["fused"][name], out["separate"][name]
        assert float(jnp.max(jnp.abs(want))) > 1e-3 * scale, name  # not trivially 0
        np.testing.assert_allclose(got, want, rtol=0, atol=RTOL * scale, err_msg=name)


def test_curve_with_fused_passes_equals_curve_with_separate_passes(loaded, monkeypatch):
    s, _, fast = loaded
    _, slow = _run(s, STEPS, monkeypatch)
    c0 = float(s.params.cohesion_pa)
    top = np.asarray(slow.top_force_n_m) / s.model.width_m
    assert np.max(np.abs(top)) > 0.1 * c0  # the run is loaded
    for field in ("top_force_n_m", "bottom_force_n_m", "top_shear_n_m"):
        np.testing.assert_allclose(np.asarray(getattr(fast, field)) / s.model.width_m,
                                   np.asarray(getattr(slow, field)) / s.model.width_m,
                                   rtol=0, atol=RTOL * c0, err_msg=field)
    np.testing.assert_allclose(fast.lateral_strain, slow.lateral_strain, rtol=0,
                               atol=RTOL * 1e-3)
