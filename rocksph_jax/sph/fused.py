"""The step's pair passes with all their sums in one pass over each table (`pairsum`).

* `kinematics`: the velocity gradient (corrected), its correction matrix B and continuity of
  `physics.velocity_gradient` and `physics.density_rate`: nine pair sums, one pass over the
  neighbour table and one over the ghost rows.
* `momentum`: the internal acceleration of `physics.acceleration` (and, with `ghost=True`,
  the mirror force of `physics.ghost_acceleration`) together with the XSPH correction of
  `physics.xsph_correction`: the XSPH sums share the momentum pass's gathers (m_j, rho_j, v_j)
  and its reduction, instead of a pair pass of their own.

The per-pair terms are those of `physics` (same formulas, same operand order), so the results
equal the unfused functions to round-off (tests/test_fused_passes.py: 1e-12 in float64).
Shapes: N particles, K neighbour slots, M ghost rows. Units SI.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rocksph_jax.sph.contact import Ghosts
from rocksph_jax.sph.gather import take
from rocksph_jax.sph.pairsum import pair_sums
from rocksph_jax.sph.physics import (
    Pairs,
    _columns,
    _ghost_v,
    _pair_force,
    corrected_gradient,
    stress_columns,
)
from rocksph_jax.sph.state import Model, Params

__all__ = ["kinematics", "momentum"]


def _kinematic_sums(vol, mass, idx, vx, vy, rx, ry, gx, gy, vxi, vyi) -> list[jax.Array]:
    """Nine sums (N,) or (M,): grad (xx, xy, yx, yy), B (xx, xy, yx, yy) and continuity, from
    the neighbour (or mirror) velocities vx, vy gathered at idx and the row velocities vxi, vyi."""
    vol_j = take(vol, idx)
    ax, ay = vol_j * gx, vol_j * gy
    dvx, dvy = vx - vxi[:, None], vy - vyi[:, None]
    rate = take(mass, idx) * ((vxi[:, None] - vx) * gx + (vyi[:, None] - vy) * gy)
    s = pair_sums(dvx * ax, dvx * ay, dvy * ax, dvy * ay,
                  rx * ax, rx * ay, ry * ax, ry * ay, rate)
    return s[:4] + [-b for b in s[4:8]] + [s[8]]


@jax.named_call
def kinematics(
    pairs: Pairs,
    v: jax.Array,
    mass: jax.Array,
    rho: jax.Array,
    corrected: bool = True,
    ghosts: Ghosts | None = None,
) -> tuple[jax.Array, jax.Array]:
    """(grad_v (N, 2, 2) 1/s, drho/dt (N,) kg/m^3/s) of `physics.velocity_gradient` and
    `physics.density_rate` with the same arguments (v (N, 2) m/s, mass (N,) kg/m, rho (N,)
    kg/m^3), from one multi-output pass per table."""
    vol = mass / rho
    p = pairs
    sums = _kinematic_sums(vol, mass, p.idx, *_columns(v, p.idx), p.rx, p.ry, p.gx, p.gy,
                           v[:, 0], v[:, 1])
    if ghosts is not None:
        g = ghosts
        vi = g.at_rows(v)
        sums_g = _kinematic_sums(vol, mass, g.idx, *_ghost_v(v, g), g.rx, g.ry, g.gx, g.gy,
                                 vi[:, 0], vi[:, 1])
        back = g.to_particles(jnp.stack(sums_g, axis=-1))
        sums = [a + back[:, c] for c, a in enumerate(sums)]
    return corrected_gradient(sums[:4], sums[4:8], corrected), sums[8]


def xsph_pair_terms(m_j, rho_i, rho_j, w, vi, vx, vy) -> list[jax.Array]:
    """The XSPH pair terms (m_j / rho_ij) W_ij (v_i - v_j), x and y, (M, K) each: m_j, rho_j,
    vx, vy gathered at the neighbour (or mirror) slots, rho_i (M,), vi (M, 2)."""
    a = m_j / (0.5 * (rho_i[:, None] + rho_j)) * w
    return [a * (vi[:, 0:1] - vx), a * (vi[:, 1:2] - vy)]


def _momentum_sums(model, params, mass, idx, geom, s_i, s_j, R_i, R_j, vi, vx, vy, rho_i,
                   rho, xsph):
    """(M, 2) momentum sums (and (M, 2) XSPH sums with `xsph`, else None) of one table.
    geom = (w, gx, gy, rx, ry, r) of the table's slots."""
    w, gx, gy, rx, ry, r = geom
    rho_j = take(rho, idx)
    fx, fy = _pair_force(model, params, s_i, s_j, R_i, R_j, w, gx, gy, vi[:, 0:1] - vx,
                         vi[:, 1:2] - vy, rx, ry, r, rho_i, rho_j)
    m_j = take(mass, idx)
    planes = [m_j * fx, m_j * fy]
    if xsph:
        planes += xsph_pair_terms(m_j, rho_i, rho_j, w, vi, vx, vy)
    s = jnp.stack(pair_sums(*planes), axis=-1)
    return s[:, :2], (s[:, 2:] if xsph else None)


@jax.named_call
def momentum(
    model: Model,
    params: Params,
    pairs: Pairs,
    v: jax.Array,
    rho: jax.Array,
    mass: jax.Array,
    sigma_eff: jax.Array,
    as_weight: jax.Array | None = None,
    xsph_eps: jax.Array | None = None,
    ghosts: Ghosts | None = None,
) -> tuple[jax.Array, jax.Array | None, jax.Array | None]:
    """(acc (N, 2), acc_ghost (N, 2) or None, xsph_dv (N, 2) or None), m/s^2 and m/s.

    acc: `physics.acceleration` (eq. 15, no contact forces); acc_ghost: with `ghosts`,
    `physics.ghost_acceleration` (the mirror images' force per unit mass, zero outside the
    band); xsph_dv: with `xsph_eps` (), `physics.xsph_correction` (with the ghost rows when
    given). One multi-output pass per table; `as_weight` (N,) as in `physics.acceleration`."""
    p = pairs
    xsph = xsph_eps is not None
    s_over, R, s_i, R_i, R_j, vx, vy = stress_columns(model, params, p.idx, v, rho, sigma_eff,
                                                      as_weight)
    acc, dv = _momentum_sums(model, params, mass, p.idx, (p.w, p.gx, p.gy, p.rx, p.ry, p.r),
                             s_i, _columns(s_over, p.idx), R_i, R_j, v, vx, vy, rho, rho, xsph)
    acc_g = None
    if ghosts is not None:
        g, rows = ghosts, ghosts.at_rows
        sxx, syy, sxy = _columns(s_over, g.idx)
        R_gi = R_gj = None
        if R is not None:
            R_gi = [rows(R[:, c]) for c in range(3)]
            rxx, ryy, rxy = _columns(R, g.idx)
            R_gj = [rxx, ryy, -rxy]  # the xy component flips in the mirror
        gvx, gvy = _ghost_v(v, g)
        acc_r, dv_r = _momentum_sums(
            model, params, mass, g.idx, (g.w, g.gx, g.gy, g.rx, g.ry, g.r),
            [rows(s) for s in s_i], [sxx, syy, -sxy], R_gi, R_gj, rows(v), gvx, gvy,
            rows(rho), rho, xsph,
        )
        back = g.to_particles(acc_r if dv_r is None else jnp.concatenate([acc_r, dv_r], -1))
        acc_g = back[:, :2]
        if xsph:
            dv = dv + back[:, 2:]
    if xsph:
        dv = -xsph_eps * dv
    return acc, acc_g, dv
