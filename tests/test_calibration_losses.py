"""Calibration losses, transforms and stations against plain numpy (no solver run)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from calibration import curves, losses, transforms


def _curves(n: int = 30, seed: int = 0):
    rng = np.random.default_rng(seed)
    e = np.linspace(2e-4, 8e-3, n)
    meas = 6e9 * e * np.exp(-((e / 5e-3) ** 4))
    sim = meas * (1 + 0.05 * rng.standard_normal(n))
    return e, sim, meas


def _np_softargmax(e, s, scale, tau):
    w = np.exp((s - s.max()) / (tau * scale))
    return np.sum(w * e) / np.sum(w)


def _np_slope(e, s, mask):
    e, s = e[mask > 0], s[mask > 0]
    return np.polyfit(e, s, 1)[0]


def test_terms_match_numpy():
    e, sim, meas = _curves()
    t = losses.make_target(e, meas, window=(0.1, 0.5), tau=0.02)
    peak = meas.max()
    np.testing.assert_allclose(float(t.peak), peak)
    mask = np.asarray(t.mask)
    i_pk = int(np.argmax(meas))
    expect = (np.arange(e.size) <= i_pk) & (meas >= 0.1 * peak) & (meas <= 0.5 * peak)
    np.testing.assert_array_equal(mask > 0, expect)
    assert mask.sum() >= 2
    np.testing.assert_allclose(float(losses.nrmse(jnp.asarray(sim), t.stress, t.peak)),
                               np.sqrt(np.mean((sim - meas) ** 2)) / peak, rtol=1e-12)
    np.testing.assert_allclose(float(losses.peak_strain(jnp.asarray(e), jnp.asarray(sim), peak,
                                                        0.02)),
                               _np_softargmax(e, sim, peak, 0.02), rtol=1e-12)
    np.testing.assert_allclose(float(losses.modulus(jnp.asarray(e), jnp.asarray(sim), t.mask)),
                               _np_slope(e, sim, mask), rtol=1e-9)


def test_residuals_and_loss_match_numpy():
    e, sim, meas = _curves(seed=1)
    w = losses.LossWeights(curve=1.0, peak_stress=0.7, peak_strain=0.3, modulus=0.2, tau=0.02)
    t = losses.make_target(e, meas)
    r = np.asarray(losses.residuals(jnp.asarray(sim), t, w))
    peak = meas.max()
    n = e.size
    mask = np.asarray(t.mask)
    ep_m = _np_softargmax(e, meas, peak, 0.02)
    ep_s = _np_softargmax(e, sim, peak, 0.02)
    E_m, E_s = _np_slope(e, meas, mask), _np_slope(e, sim, mask)
    expect = np.concatenate([
        np.sqrt(1.0 / n) * (sim - meas) / peak,
        [np.sqrt(0.7) * (sim.max() - peak) / peak, np.sqrt(0.3) * (ep_s - ep_m) / ep_m,
         np.sqrt(0.2) * (E_s - E_m) / E_m, 0.0, 0.0, 0.0]])  # post-peak weights 0
    np.testing.assert_allclose(r, expect, rtol=1e-9, atol=1e-15)
    L = float(losses.loss(jnp.asarray(sim), t, w))
    nrmse = np.sqrt(np.mean((sim - meas) ** 2)) / peak
    np.testing.assert_allclose(L, nrmse**2 + 0.7 * ((sim.max() - peak) / peak) ** 2
                               + 0.3 * ((ep_s - ep_m) / ep_m) ** 2
                               + 0.2 * ((E_s - E_m) / E_m) ** 2, rtol=1e-9)
    terms = losses.loss_terms(sim, t, w)
    np.testing.assert_allclose(terms["nrmse"], nrmse, rtol=1e-9)
    np.testing.assert_allclose(terms["loss"], L, rtol=1e-12)
    # a curve fitted to itself has zero loss, and the loss is differentiable
    assert float(losses.loss(jnp.asarray(meas), t, w)) == pytest.approx(0.0, abs=1e-28)
    g = jax.grad(lambda s: losses.loss(s, t, w))(jnp.asarray(sim))
    assert np.all(np.isfinite(np.asarray(g)))


def _np_post_peak(e, s, meas, tau=0.02):
    """Post-peak features of `s` on the stations of the measured curve `meas` (plain numpy)."""
    peak, i_pk = meas.max(), int(np.argmax(meas))
    post = np.arange(e.size) >= i_pk
    tail = post & (e >= e[i_pk] + 0.75 * (e[-1] - e[i_pk]))
    gaps = np.diff(e)
    de = 0.5 * (np.r_[gaps[0], gaps] + np.r_[gaps, gaps[-1]])
    above = 1.0 / (1.0 + np.exp(-(s - 0.5 * peak) / (tau * peak)))
    drop = np.sum(de[post] * above[post])
    residual = s[tail].mean()
    ee, ss = e[i_pk:], s[i_pk:]
    energy = np.sum(0.5 * (ss[1:] + ss[:-1]) * np.diff(ee))
    return drop, residual, energy


def test_post_peak_features_match_numpy():
    """Drop strain, residual level and post-peak energy against numpy, on a curve that drops to
    a residual plateau; the weighted residuals, zero on the measured curve itself."""
    e = np.linspace(2e-4, 1.2e-2, 40)
    meas = 6e9 * e * np.exp(-((e / 5e-3) ** 4)) + 4e6 * (e > 5e-3) * (1 - np.exp(-(e / 6e-3) ** 6))
    sim = meas * (1 + 0.03 * np.sin(300 * e)) + 1e6 * (e > 8e-3)
    w = losses.LossWeights(drop_strain=0.5, residual=0.4, energy=0.3)
    t = losses.make_target(e, meas)
    peak = meas.max()
    ep_m = _np_softargmax(e, meas, peak, 0.02)
    for name, got, want in zip(("drop", "residual", "energy"),
                               (t.drop_strain, t.residual, t.energy), _np_post_peak(e, meas, meas),
                               strict=True):
        np.testing.assert_allclose(float(got), want, rtol=1e-12, err_msg=name)
    d, r, W = _np_post_peak(e, sim, meas)
    dm, rm, Wm = _np_post_peak(e, meas, meas)
    expect = [np.sqrt(0.5) * (d - dm) / ep_m, np.sqrt(0.4) * (r - rm) / peak,
              np.sqrt(0.3) * (W - Wm) / (peak * ep_m)]
    res = np.asarray(losses.residuals(jnp.asarray(sim), t, w))
    np.testing.assert_allclose(res[-3:], expect, rtol=1e-9, atol=1e-15)
    assert all(abs(v) > 1e-3 for v in expect)  # the perturbation is seen by every feature
    terms = losses.loss_terms(sim, t, w)
    np.testing.assert_allclose(terms["residual_error"], (r - rm) / peak, rtol=1e-9)
    assert float(losses.loss(jnp.asarray(meas), t, w)) == pytest.approx(0.0, abs=1e-28)
    g = jax.grad(lambda s: losses.loss(s, t, w))(jnp.asarray(sim))
    assert np.all(np.isfinite(np.asarray(g))) and np.any(np.asarray(g)[-10:] != 0)
    with pytest.raises(ValueError, match="energy"):
        losses.LossWeights(energy=-0.1)


def test_weights_and_window_are_checked():
    with pytest.raises(ValueError, match="peak_stress"):
        losses.LossWeights(peak_stress=-1.0)
    with pytest.raises(ValueError, match="tau"):
        losses.LossWeights(tau=0.0)
    e, _, meas = _curves()
    with pytest.raises(ValueError, match="window"):
        losses.make_target(e, meas, window=(0.6, 0.5))


def test_transforms_round_trip_and_bounds():
    names = ["cohesion_MPa", "softening_threshold", "weibull_log10_k", "weibull_m",
             "friction_angle_deg", "platen_friction", "residual_cohesion_MPa"]
    sp = transforms.specs(names)
    x = np.array([15.0, 0.003, 29.0, 9.0, 45.0, 0.3, 1.5])
    z = transforms.to_latent(sp, x)
    np.testing.assert_allclose(np.asarray(transforms.from_latent(sp, jnp.asarray(z))), x,
                               rtol=1e-12)
    np.testing.assert_allclose(transforms.from_latent_np(sp, z), x, rtol=1e-13)
    # the analytic slope dx/dz against jax
    J = jax.jacfwd(lambda zz: transforms.from_latent(sp, zz))(jnp.asarray(z))
    np.testing.assert_allclose(np.diag(np.asarray(J)), transforms.latent_slope(sp, z),
                               rtol=1e-10)
    # any latent value maps strictly inside the bounds
    big = transforms.from_latent_np(sp, np.full(len(sp), 40.0))
    small = transforms.from_latent_np(sp, np.full(len(sp), -40.0))
    for s, hi, lo in zip(sp, big, small, strict=True):
        assert s.lo <= lo < hi <= s.hi
    # far ends (a Laplace interval of a flat direction reaches |z| ~ 1e3): no overflow, the bounds
    far = transforms.from_latent_np(sp, np.full(len(sp), -1e3))
    for s, v in zip(sp, far, strict=True):
        if s.kind == "sigmoid":
            assert v == s.lo and transforms.from_latent_np([s], [1e3])[0] == s.hi
    # softplus and identity kinds
    soft = transforms.ParamSpec("a", "cohesion_pa", "material", "MPa", 1e6, 0.0, np.inf,
                                "softplus", 10.0)
    ident = transforms.ParamSpec("b", "weibull_m", "material", "1", 1.0, 0.0, np.inf,
                                 "identity", 2.0)
    z2 = transforms.to_latent([soft, ident], [15.0, 9.0])
    np.testing.assert_allclose(transforms.from_latent_np([soft, ident], z2), [15.0, 9.0])
    np.testing.assert_allclose(np.asarray(transforms.from_latent([soft, ident],
                                                                 jnp.asarray(z2))), [15.0, 9.0])


def test_transform_errors_name_the_field():
    with pytest.raises(ValueError, match="weibull_q.*allowed"):
        transforms.specs(["weibull_q"])
    with pytest.raises(ValueError, match="more than once"):
        transforms.specs(["weibull_m", "weibull_m"])
    with pytest.raises(ValueError, match=r"cohesion_MPa = -1.0 MPa is out of range"):
        transforms.to_latent(transforms.specs(["cohesion_MPa"]), [-1.0])
    with pytest.raises(ValueError, match="NAME=VALUE"):
        transforms.parse_assignments(["cohesion_MPa"])
    with pytest.raises(ValueError, match="as a number"):
        transforms.parse_assignments(["cohesion_MPa=abc"])
    assert transforms.parse_assignments(["weibull_m = 7"]) == {"weibull_m": 7.0}


def test_stations_interpolate_the_records():
    rec_e = np.array([1e-4, 3e-4, 6e-4, 1e-3])
    rec_s = np.array([1.0, 2.0, 5.0, 4.0])
    st = curves.make_stations([5e-5, 3e-4, 8e-4, 1e-3], rec_e)
    ext_e, ext_s = np.r_[0.0, rec_e], np.r_[0.0, rec_s]
    got = np.asarray(curves.sample(jnp.asarray(ext_e), jnp.asarray(ext_s), st))
    np.testing.assert_allclose(got, np.interp(st.strain, ext_e, ext_s), rtol=1e-12)
    with pytest.raises(ValueError, match="out of range"):
        curves.make_stations([1e-4, 2e-3], rec_e)
    with pytest.raises(ValueError, match="increasing"):
        curves.make_stations([3e-4, 2e-4], rec_e)


def test_resample_averages_repeated_strains_and_adds_the_origin():
    e = np.array([1e-4, 2e-4, 2e-4, 4e-4])
    s = np.array([1.0, 2.0, 4.0, 5.0])
    at = np.array([5e-5, 2e-4, 3e-4])
    np.testing.assert_allclose(curves.resample(e, s, at), [0.5, 3.0, 4.0])
    with pytest.raises(ValueError, match="out of range"):
        curves.resample(e, s, np.array([5e-4]))


def test_load_curve_reads_webplotdigitizer_percent(tmp_path):
    p = tmp_path / "wpd.csv"
    p.write_text("X,Y\n0.1,5\n0.2,10\n0.3,12\n")
    e, s = curves.load_curve(p, "percent")
    np.testing.assert_allclose(e, [1e-3, 2e-3, 3e-3])
    np.testing.assert_allclose(s, [5e6, 10e6, 12e6])
