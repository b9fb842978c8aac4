"""SPH rates on the dense (N, K) neighbour table: gathers and masked row sums, no scatters.

* `pair_geometry`: pair vectors x_ij = X0_ij + u_ij, safe distances, W and grad_i W.
* `velocity_gradient` and `density_rate` (continuity, paper eq. 4).
* `acceleration`: momentum with Monaghan artificial viscosity and Monaghan/Gray artificial
  stress (paper eqs. 13-16), on the damage-weakened stress.
* `xsph_correction`: XSPH with the sign that smooths (DESIGN; the paper's eq. 17 flips it).
* `ghost_acceleration`: the platen force of the mirror images (`contact.Ghosts`); the other
  rates take the same `ghosts` to complete the kernel of particles near a platen. The ghost
  table has one row per particle of a band near the platens (M rows, `Ghosts.rows`); its sums
  are gathered back to the N particles (`Ghosts.to_particles`, zero outside the band).

Shapes: N particles, K neighbour slots. Units SI. Stress (N, 4) = (xx, yy, xy, zz), tension +.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from rocksph_jax import kernels
from rocksph_jax.contact import Ghosts, mirror_vector
from rocksph_jax.neighbours import NeighbourList
from rocksph_jax.state import XX, XY, YY, Model, Params

__all__ = [
    "Pairs",
    "pair_geometry",
    "velocity_gradient",
    "density_rate",
    "acceleration",
    "xsph_correction",
    "artificial_stress_tensor",
    "ghost_acceleration",
]

AV_ETA2 = 0.01  # eta^2 / h^2 in the viscosity denominator
ART_STRESS_EXPONENT = 4


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Pairs:
    """Per-pair geometry. idx, mask (N, K); rij (N, K, 2) = x_i - x_j (m); r (N, K) safe norm;
    w (N, K) kernel (1/m^2), zero on padded slots; gw (N, K, 2) grad_i W (1/m^3), zero there."""

    idx: jax.Array
    mask: jax.Array
    rij: jax.Array
    r: jax.Array
    w: jax.Array
    gw: jax.Array


def _gather(a: jax.Array, idx: jax.Array) -> jax.Array:
    return a[idx]


@jax.named_call
def pair_geometry(model: Model, X0: jax.Array, u: jax.Array, nbrs: NeighbourList) -> Pairs:
    h = model.h_m
    idx, mask = nbrs.idx, nbrs.mask
    rij = (X0[:, None, :] - X0[idx]) + (u[:, None, :] - u[idx])
    r2 = jnp.sum(rij * rij, axis=-1)
    ok = mask & (r2 > 0)
    # double where: padded slots (r = 0) never reach sqrt or a division
    r = jnp.sqrt(jnp.where(ok, r2, h * h))
    w = jnp.where(ok, kernels.w(r, h), 0.0)
    gw = jnp.where(ok[..., None], kernels.grad_w(rij, r, h), 0.0)
    return Pairs(idx, ok, rij, r, w, gw)


@jax.named_call
def velocity_gradient(
    pairs: Pairs,
    v: jax.Array,
    mass: jax.Array,
    rho: jax.Array,
    corrected: bool = True,
    ghosts: Ghosts | None = None,
) -> jax.Array:
    """grad_v[i, a, b] = dv_a/dx_b (N, 2, 2), 1/s.

    Plain SPH: sum_j (m_j / rho_j) (v_j - v_i)_a dW_ij/dx_i^b. With `corrected` (default) the
    kernel-gradient correction (Randles-Libersky / Bonet-Lok) right-multiplies by B_i^-1, with
    B_i = sum_j (m_j / rho_j) (x_j - x_i) (x) grad_i W_ij, so a linear velocity field has the exact
    gradient also at free surfaces and flaw faces, where plain SPH's kernel deficiency would
    soften the boundary layer. The momentum equation is untouched, so momentum stays conserved.
    With `ghosts` the mirror images across the platens join both sums (their velocities mirrored
    about the platen velocity), so the platen motion enters the strain rate of its contact rows.
    """
    vol = mass / rho
    vol_j = vol[pairs.idx]  # (N, K)
    dv = v[pairs.idx] - v[:, None, :]  # (N, K, 2)
    grad = jnp.einsum("nk,nka,nkb->nab", vol_j, dv, pairs.gw)
    if ghosts is not None:
        vol_g = vol[ghosts.idx]
        dvg = mirror_vector(v[ghosts.idx], ghosts.wall_vy) - ghosts.at_rows(v)[:, None, :]
        grad_g = jnp.einsum("nk,nka,nkb->nab", vol_g, dvg, ghosts.gw)
        grad = grad + ghosts.to_particles(grad_g)
    if not corrected:
        return grad
    B = jnp.einsum("nk,nka,nkb->nab", vol_j, -pairs.rij, pairs.gw)
    if ghosts is not None:
        B_g = jnp.einsum("nk,nka,nkb->nab", vol_g, -ghosts.rij, ghosts.gw)
        B = B + ghosts.to_particles(B_g)
    det = B[:, 0, 0] * B[:, 1, 1] - B[:, 0, 1] * B[:, 1, 0]
    ok = jnp.abs(det) > 0.05  # isolated or nearly collinear neighbourhoods: plain SPH
    inv_det = 1.0 / jnp.where(ok, det, 1.0)
    Binv = (
        jnp.stack(
            [jnp.stack([B[:, 1, 1], -B[:, 0, 1]], -1), jnp.stack([-B[:, 1, 0], B[:, 0, 0]], -1)], -2
        )
        * inv_det[:, None, None]
    )
    eye = jnp.eye(2, dtype=grad.dtype)
    Binv = jnp.where(ok[:, None, None], Binv, eye)
    return jnp.einsum("nac,ncb->nab", grad, Binv)


@jax.named_call
def density_rate(
    pairs: Pairs, v: jax.Array, mass: jax.Array, ghosts: Ghosts | None = None
) -> jax.Array:
    """Continuity: drho_i/dt = sum_j m_j (v_i - v_j) . grad_i W_ij; (N,) kg/m^3/s (plus the
    mirror images with `ghosts`)."""
    dv = v[:, None, :] - v[pairs.idx]
    rate = jnp.sum(mass[pairs.idx] * jnp.sum(dv * pairs.gw, axis=-1), axis=1)
    if ghosts is not None:
        dvg = ghosts.at_rows(v)[:, None, :] - mirror_vector(v[ghosts.idx], ghosts.wall_vy)
        rate_g = jnp.sum(mass[ghosts.idx] * jnp.sum(dvg * ghosts.gw, axis=-1), axis=1)
        rate = rate + ghosts.to_particles(rate_g)
    return rate


def _principal_map(a, b, d, f, fprime):
    """Apply scalar f to the eigenvalues of the symmetric 2x2 [[a, b], [b, d]] (batched).

    Written with a divided difference so equal eigenvalues are safe (double where)."""
    mean = 0.5 * (a + d)
    half = 0.5 * (a - d)
    rad2 = half * half + b * b
    tiny = 1e-12 * (a * a + d * d + b * b) + 1e-30
    ok = rad2 > tiny
    rad = jnp.sqrt(jnp.where(ok, rad2, 1.0))
    lp, lm = mean + rad, mean - rad
    fp, fm = f(lp), f(lm)
    dd = jnp.where(ok, (fp - fm) / (2.0 * rad), fprime(mean))
    iso = 0.5 * (fp + fm)
    return iso + dd * half, iso - dd * half, dd * b


def artificial_stress_tensor(sigma: jax.Array, rho: jax.Array, eps: jax.Array) -> jax.Array:
    """Monaghan/Gray artificial stress R_i (N, 3) = (xx, yy, xy) in Pa m^6/kg^2 units of
    sigma/rho^2: in principal axes R = -eps sigma_p / rho^2 for tensile sigma_p, else 0."""
    rxx, ryy, rxy = _principal_map(
        sigma[:, XX],
        sigma[:, YY],
        sigma[:, XY],
        lambda s: jnp.maximum(s, 0.0),
        lambda s: (s > 0).astype(s.dtype),
    )
    scale = -eps / (rho * rho)
    return jnp.stack([rxx, ryy, rxy], axis=-1) * scale[:, None]


def _pair_stress(sig_over_rho2: jax.Array, idx: jax.Array) -> jax.Array:
    """S_ij = sigma_i/rho_i^2 + sigma_j/rho_j^2 for (N, 3) in-plane components -> (N, K, 3)."""
    return sig_over_rho2[:, None, :] + sig_over_rho2[idx]


def _contract(s3: jax.Array, gw: jax.Array) -> jax.Array:
    """(S . gw)_a for symmetric S given as (..., 3) = (xx, yy, xy)."""
    fx = s3[..., 0] * gw[..., 0] + s3[..., 2] * gw[..., 1]
    fy = s3[..., 2] * gw[..., 0] + s3[..., 1] * gw[..., 1]
    return jnp.stack([fx, fy], axis=-1)


def _pair_force(model, params, S, Ri, Rj, w, gw, vij, rij, r, rho_i, rho_j):
    """Per-pair momentum term (N, M, 2) without the m_j factor: stress S (N, M, 3) =
    sigma_i/rho_i^2 + sigma_j/rho_j^2, artificial stress Ri (N, 3) and Rj (N, M, 3) (or None),
    and Monaghan viscosity on approaching pairs."""
    if Ri is not None:
        w_dx = kernels.w(jnp.asarray(model.dx_m, rho_i.dtype), model.h_m)
        f = (w / w_dx) ** ART_STRESS_EXPONENT
        S = S + f[..., None] * (Ri[:, None, :] + Rj)
    force = _contract(S, gw)
    h = model.h_m
    vr = jnp.sum(vij * rij, axis=-1)
    phi = h * jnp.minimum(vr, 0.0) / (r * r + AV_ETA2 * h * h)
    rho_bar = 0.5 * (rho_i[:, None] + rho_j)
    c = params.p_wave_speed_m_s
    pi_ij = (-params.av_alpha * c * phi + params.av_beta * phi * phi) / rho_bar
    return force - pi_ij[..., None] * gw


def _stress_terms(model: Model, params: Params, rho: jax.Array, sigma_eff: jax.Array):
    s_over = sigma_eff[:, :3] / (rho * rho)[:, None]
    R = None
    if model.artificial_stress:
        R = artificial_stress_tensor(sigma_eff, rho, params.artificial_stress_eps)
    return s_over, R


@jax.named_call
def acceleration(
    model: Model,
    params: Params,
    pairs: Pairs,
    v: jax.Array,
    rho: jax.Array,
    mass: jax.Array,
    sigma_eff: jax.Array,
) -> jax.Array:
    """Internal acceleration (N, 2), m/s^2 (eq. 15), without contact forces."""
    idx = pairs.idx
    s_over, R = _stress_terms(model, params, rho, sigma_eff)
    S = _pair_stress(s_over, idx)  # (N, K, 3)
    Rj = None if R is None else R[idx]
    vij = v[:, None, :] - v[idx]
    force = _pair_force(
        model, params, S, R, Rj, pairs.w, pairs.gw, vij, pairs.rij, pairs.r, rho, rho[idx]
    )
    return jnp.sum(mass[idx][..., None] * force, axis=1)


@jax.named_call
def ghost_acceleration(
    model: Model,
    params: Params,
    ghosts: Ghosts,
    v: jax.Array,
    rho: jax.Array,
    mass: jax.Array,
    sigma_eff: jax.Array,
) -> jax.Array:
    """Acceleration (N, 2), m/s^2, of each particle from the mirror images of its neighbours and
    of itself across its platen: the same pair terms as `acceleration`, with mirrored stress
    (xy sign flipped) and velocity. Times the mass it is the platen force on the particle.
    Computed on the ghost rows only (the band near the platens), zero elsewhere."""
    idx, rows = ghosts.idx, ghosts.at_rows
    s_over, R = _stress_terms(model, params, rho, sigma_eff)
    flip = jnp.asarray([1.0, 1.0, -1.0], rho.dtype)  # (xx, yy, xy): xy flips in the mirror
    S = rows(s_over)[:, None, :] + s_over[idx] * flip
    Ri, Rj = (None, None) if R is None else (rows(R), R[idx] * flip)
    vij = rows(v)[:, None, :] - mirror_vector(v[idx], ghosts.wall_vy)
    g = ghosts
    force = _pair_force(model, params, S, Ri, Rj, g.w, g.gw, vij, g.rij, g.r, rows(rho), rho[idx])
    return ghosts.to_particles(jnp.sum(mass[idx][..., None] * force, axis=1))


@jax.named_call
def xsph_correction(
    pairs: Pairs,
    v: jax.Array,
    rho: jax.Array,
    mass: jax.Array,
    eps: jax.Array,
    ghosts: Ghosts | None = None,
) -> jax.Array:
    """XSPH velocity correction (N, 2): -eps sum_j (m_j / rho_ij) (v_i - v_j) W_ij (plus the
    mirror images with `ghosts`)."""
    idx = pairs.idx
    rho_bar = 0.5 * (rho[:, None] + rho[idx])
    vij = v[:, None, :] - v[idx]
    dv = jnp.sum((mass[idx] / rho_bar * pairs.w)[..., None] * vij, axis=1)
    if ghosts is not None:
        gi = ghosts.idx
        rho_g = 0.5 * (ghosts.at_rows(rho)[:, None] + rho[gi])
        vig = ghosts.at_rows(v)[:, None, :] - mirror_vector(v[gi], ghosts.wall_vy)
        dv_g = jnp.sum((mass[gi] / rho_g * ghosts.w)[..., None] * vig, axis=1)
        dv = dv + ghosts.to_particles(dv_g)
    return -eps * dv
