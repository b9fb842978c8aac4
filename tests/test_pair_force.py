"""The per-pair momentum term `physics._pair_force` against a numpy transcription of eq. 15.

(sigma_i / rho_i^2 + sigma_j / rho_j^2 + f^n (R_i + R_j) - Pi_ij I) . grad_i W_ij, with the
Monaghan viscosity in its textbook form, Pi_ij = (-alpha c phi + beta phi^2) / rho_bar for
approaching pairs, phi = h v_ij . x_ij / (r^2 + 0.01 h^2), rho_bar = (rho_i + rho_j) / 2, and
f = W_ij / W(dx): the solver writes Pi over one denominator (docs/performance.md, Speed XIII).
Float64, random pairs, approaching and receding, to 1e-12 of each term's physical scale.
"""

import jax.numpy as jnp
import numpy as np

from rocksph_jax.case import config
from rocksph_jax.sph import kernels, physics


def _numpy_force(model, params, s_i, s_j, R_i, R_j, w, gx, gy, vx, vy, rx, ry, r, rho_i, rho_j):
    h, c = model.h_m, float(params.p_wave_speed_m_s)
    alpha, beta = float(params.av_alpha), float(params.av_beta)
    S = [a[:, None] + b for a, b in zip(s_i, s_j, strict=True)]
    if R_i is not None:
        f = (w / float(kernels.w(jnp.asarray(model.dx_m), h))) ** physics.ART_STRESS_EXPONENT
        S = [x + f * (a[:, None] + b) for x, a, b in zip(S, R_i, R_j, strict=True)]
    vr = vx * rx + vy * ry
    phi = np.where(vr < 0, h * vr / (r * r + 0.01 * h * h), 0.0)
    pi = (-alpha * c * phi + beta * phi * phi) / (0.5 * (rho_i[:, None] + rho_j))
    sxx, syy, sxy = S
    return (sxx - pi) * gx + sxy * gy, sxy * gx + (syy - pi) * gy


def _jnp(a):
    if a is None:
        return None
    return [jnp.asarray(x) for x in a] if isinstance(a, list) else jnp.asarray(a)


def test_pair_force_matches_eq15_with_textbook_viscosity():
    s = config.build(config.load_case(None, ['numerics.dtype="float64"']))
    model, params = s.model, s.params
    h, m, k = model.h_m, 7, 5
    rng = np.random.default_rng(3)
    rho0, c0 = float(params.density_kg_m3), float(params.cohesion_pa)
    rho_i = rho0 * (1 + 0.01 * rng.standard_normal(m))
    rho_j = rho0 * (1 + 0.01 * rng.standard_normal((m, k)))
    s_i = [c0 / rho0**2 * rng.standard_normal(m) for _ in range(3)]
    s_j = [c0 / rho0**2 * rng.standard_normal((m, k)) for _ in range(3)]
    R_i = [0.1 * c0 / rho0**2 * rng.standard_normal(m) for _ in range(3)]
    R_j = [0.1 * c0 / rho0**2 * rng.standard_normal((m, k)) for _ in range(3)]
    ang = rng.uniform(0, 2 * np.pi, (m, k))
    r = h * rng.uniform(0.3, 1.9, (m, k))
    rx, ry = r * np.cos(ang), r * np.sin(ang)
    w = np.asarray(kernels.w(jnp.asarray(r), h))
    f = np.asarray(kernels.dw_dr(jnp.asarray(r), h)) / r
    gx, gy = f * rx, f * ry
    speed = 1.0  # m/s, relative pair velocities of both signs of v . x
    vx, vy = speed * rng.standard_normal((m, k)), speed * rng.standard_normal((m, k))
    assert np.any(vx * rx + vy * ry < 0) and np.any(vx * rx + vy * ry > 0)
    c = float(params.p_wave_speed_m_s)
    # the scale of the term: (stress + viscosity pressure) / rho^2 times |grad W| ~ 1/h^3
    scale = (c0 + rho0 * c * speed) / rho0**2 / h**3
    for R in ((None, None), (R_i, R_j)):
        args = (s_i, s_j, *R, w, gx, gy, vx, vy, rx, ry, r, rho_i, rho_j)
        got = physics._pair_force(model, params, *[_jnp(a) for a in args])
        want = _numpy_force(model, params, *args)
        for g, w_ in zip(got, want, strict=True):
            assert np.max(np.abs(w_)) > 1e-3 * scale  # not trivially 0
            np.testing.assert_allclose(np.asarray(g), w_, rtol=0, atol=1e-12 * scale)
