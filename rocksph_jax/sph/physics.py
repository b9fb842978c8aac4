"""SPH rates on the dense (N, K) neighbour table: gathers and masked row sums, no scatters.

* `pair_geometry`: pair vectors x_ij = X0_ij + u_ij, safe distances, W and grad_i W.
* `velocity_gradient` and `density_rate` (continuity, paper eq. 4).
* `acceleration`: momentum with Monaghan artificial viscosity and Monaghan/Gray artificial
  stress (paper eqs. 13-16), on the damage-weakened stress.
* `xsph_correction`: XSPH with the sign that smooths (the sign printed in the paper's eq. 17
  would amplify the velocity differences it is meant to damp).
* `ghost_acceleration`: the platen force of the mirror images (`contact.Ghosts`); the other
  rates take the same `ghosts` to complete the kernel of particles near a platen. The ghost
  table has one row per particle of a band near the platens (M rows, `Ghosts.rows`); its sums
  are gathered back to the N particles (`Ghosts.to_particles`, zero outside the band).

The step (`integrate.step`) runs these rates through `fused.kinematics` and `fused.momentum`:
the same pair terms with all the sums of a table in one pass (`pairsum.pair_sums`); the
functions here are the reference they are tested against (tests/test_fused_passes.py).

Shapes: N particles, K neighbour slots. Units SI. Stress (N, 4) = (xx, yy, xy, zz), tension +.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from rocksph_jax.sph import kernels, smooth
from rocksph_jax.sph.contact import Ghosts
from rocksph_jax.sph.gather import materialise, take
from rocksph_jax.sph.neighbours import NeighbourList
from rocksph_jax.sph.state import XX, XY, YY, ZZ, Model, Params

__all__ = [
    "Pairs",
    "pair_geometry",
    "velocity_gradient",
    "corrected_gradient",
    "density_rate",
    "acceleration",
    "xsph_correction",
    "artificial_stress_tensor",
    "artificial_stress_weight",
    "ghost_acceleration",
]

AV_ETA2 = 0.01  # eta^2 / h^2 in the viscosity denominator
ART_STRESS_EXPONENT = 4
AS_FULL_DAMAGE = 0.5  # damage at which the "tension" artificial stress acts in full (fail_mode 1)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Pairs:
    """Per-pair geometry, one (N, K) array per component (structure of arrays: XLA:CPU reads
    and fuses contiguous (N, K) planes, not interleaved (N, K, 2) ones; docs/performance.md).
    idx, mask (N, K); rx, ry = x_i - x_j (m); r = |x_i - x_j| (m), 3h on padded slots
    (`kernels.pair_terms`); w kernel (1/m^2) and gx, gy = grad_i W (1/m^3), zero on padded slots."""

    idx: jax.Array
    mask: jax.Array
    rx: jax.Array
    ry: jax.Array
    r: jax.Array
    w: jax.Array
    gx: jax.Array
    gy: jax.Array


def _columns(a: jax.Array, idx: jax.Array) -> list[jax.Array]:
    """Each column of the per-particle a (N, F) gathered at idx: F arrays of idx.shape."""
    return [take(a[:, c], idx) for c in range(a.shape[1])]


def _ghost_v(v: jax.Array, ghosts: Ghosts) -> tuple[jax.Array, jax.Array]:
    """Velocity components (M, K+1) of the mirror images at the ghost slots: tangential as the
    particle's, normal mirrored about the platen velocity wall_vy."""
    vx, vy = _columns(v, ghosts.idx)
    return vx, 2.0 * ghosts.wall_vy[:, None] - vy


@jax.named_call
def pair_geometry(model: Model, X0: jax.Array, u: jax.Array, nbrs: NeighbourList) -> Pairs:
    h = model.h_m
    idx, mask = nbrs.idx, nbrs.mask
    x0x, x0y = _columns(X0, idx)
    ux, uy = _columns(u, idx)
    rx = (X0[:, 0:1] - x0x) + (u[:, 0:1] - ux)
    ry = (X0[:, 1:2] - x0y) + (u[:, 1:2] - uy)
    r2 = rx * rx + ry * ry
    ok = mask & (r2 > 0)
    r, w, gx, gy = kernels.pair_terms(r2, ok, h, rx, ry)
    return Pairs(idx, ok, rx, ry, r, w, gx, gy)


def _sum_k(a: jax.Array) -> jax.Array:
    return jnp.sum(a, axis=1)


def _grad_and_b(vol, idx, vx, vy, rx, ry, gx, gy, vxi, vyi):
    """Pair sums of the velocity gradient and of the correction matrix B, 8 arrays (N,), from
    the neighbour (or mirror) velocities vx, vy gathered at idx and the row velocities vxi, vyi."""
    vol_j = take(vol, idx)
    ax, ay = vol_j * gx, vol_j * gy
    dvx, dvy = vx - vxi[:, None], vy - vyi[:, None]
    grad = [_sum_k(dvx * ax), _sum_k(dvx * ay), _sum_k(dvy * ax), _sum_k(dvy * ay)]
    b = [-_sum_k(rx * ax), -_sum_k(rx * ay), -_sum_k(ry * ax), -_sum_k(ry * ay)]
    return grad, b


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
    p = pairs
    grad, B = _grad_and_b(vol, p.idx, *_columns(v, p.idx), p.rx, p.ry, p.gx, p.gy, v[:, 0],
                          v[:, 1])
    if ghosts is not None:
        g = ghosts
        vi = g.at_rows(v)
        grad_g, B_g = _grad_and_b(vol, g.idx, *_ghost_v(v, g), g.rx, g.ry, g.gx, g.gy,
                                  vi[:, 0], vi[:, 1])
        grad = [a + g.to_particles(b) for a, b in zip(grad, grad_g, strict=True)]
        B = [a + g.to_particles(b) for a, b in zip(B, B_g, strict=True)]
    return corrected_gradient(grad, B, corrected)


def corrected_gradient(grad: list[jax.Array], B: list[jax.Array], corrected: bool) -> jax.Array:
    """grad_v (N, 2, 2) from the plain pair sums grad = (xx, xy, yx, yy) (N,) each, 1/s, and
    B (the same order, dimensionless): grad @ B^-1 with `corrected`, else grad itself; where
    |det B| <= 0.05 (isolated or nearly collinear neighbourhoods) plain SPH."""
    gxx, gxy, gyx, gyy = grad
    if not corrected:
        return jnp.stack([jnp.stack([gxx, gxy], -1), jnp.stack([gyx, gyy], -1)], -2)
    bxx, bxy, byx, byy = B
    det = bxx * byy - bxy * byx
    ok = jnp.abs(det) > 0.05  # isolated or nearly collinear neighbourhoods: plain SPH
    inv_det = 1.0 / jnp.where(ok, det, 1.0)
    one, zero = jnp.ones_like(det), jnp.zeros_like(det)
    ixx = jnp.where(ok, byy * inv_det, one)
    ixy = jnp.where(ok, -bxy * inv_det, zero)
    iyx = jnp.where(ok, -byx * inv_det, zero)
    iyy = jnp.where(ok, bxx * inv_det, one)
    # grad @ B^-1, unrolled
    out = [gxx * ixx + gxy * iyx, gxx * ixy + gxy * iyy, gyx * ixx + gyy * iyx,
           gyx * ixy + gyy * iyy]
    return jnp.stack([jnp.stack(out[:2], -1), jnp.stack(out[2:], -1)], -2)


def _rate_sum(mass, idx, vx, vy, gx, gy, vxi, vyi):
    return _sum_k(take(mass, idx) * ((vxi[:, None] - vx) * gx + (vyi[:, None] - vy) * gy))


@jax.named_call
def density_rate(
    pairs: Pairs, v: jax.Array, mass: jax.Array, ghosts: Ghosts | None = None
) -> jax.Array:
    """Continuity: drho_i/dt = sum_j m_j (v_i - v_j) . grad_i W_ij; (N,) kg/m^3/s (plus the
    mirror images with `ghosts`)."""
    p = pairs
    rate = _rate_sum(mass, p.idx, *_columns(v, p.idx), p.gx, p.gy, v[:, 0], v[:, 1])
    if ghosts is not None:
        g = ghosts
        vi = g.at_rows(v)
        rate = rate + g.to_particles(
            _rate_sum(mass, g.idx, *_ghost_v(v, g), g.gx, g.gy, vi[:, 0], vi[:, 1])
        )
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


def _pair_force(model, params, s_i, s_j, R_i, R_j, w, gx, gy, vx, vy, rx, ry, r, rho_i, rho_j):
    """Per-pair momentum term (fx, fy), each (M, K), without the m_j factor: stress
    S = sigma_i/rho_i^2 + sigma_j/rho_j^2 from s_i (3 arrays (M,): xx, yy, xy) and s_j (3 arrays
    (M, K)), artificial stress R_i, R_j likewise (or None), and Monaghan viscosity on
    approaching pairs (vx, vy = v_i - v_j)."""
    sxx, syy, sxy = (a[:, None] + b for a, b in zip(s_i, s_j, strict=True))
    if R_i is not None:
        w_dx = kernels.w(jnp.asarray(model.dx_m, rho_i.dtype), model.h_m)
        f = (w / w_dx) ** ART_STRESS_EXPONENT
        sxx, syy, sxy = (s + f * (a[:, None] + b)
                         for s, a, b in zip((sxx, syy, sxy), R_i, R_j, strict=True))
    h = model.h_m
    vr = vx * rx + vy * ry
    # Monaghan viscosity Pi_ij = (-alpha c phi + beta phi^2) / rho_bar, phi = h min(vr, 0) / q,
    # q = r^2 + eta^2 h^2, rho_bar = (rho_i + rho_j) / 2, over one denominator and divided in
    # each force component: XLA:CPU writes a division that has several readers out as an (M, K)
    # plane, and a division with one reader fuses into the pass (docs/performance.md, Speed XIII)
    hm = h * jnp.minimum(vr, 0.0)
    q = r * r + AV_ETA2 * h * h
    num = 2.0 * hm * (params.av_beta * hm - params.av_alpha * params.p_wave_speed_m_s * q)
    den = q * q * (rho_i[:, None] + rho_j)  # Pi_ij = num / den
    return sxx * gx + sxy * gy - num * gx / den, sxy * gx + syy * gy - num * gy / den


def _stress_terms(model: Model, params: Params, rho: jax.Array, sigma_eff: jax.Array,
                  as_weight: jax.Array | None = None):
    """sigma/rho^2 and the artificial stress (N, 3) each, materialised once per particle; the
    artificial stress times `as_weight` (N,) in [0, 1] where given (`artificial_stress_weight`)."""
    s_over = materialise(sigma_eff[:, :3] / (rho * rho)[:, None])
    R = None
    if model.artificial_stress:
        eps = params.artificial_stress_eps
        if as_weight is not None:
            eps = eps * as_weight
        R = materialise(artificial_stress_tensor(sigma_eff, rho, eps))
    return s_over, R


def artificial_stress_weight(
    model: Model, params: Params, sigma_eff: jax.Array, damage_cbrt: jax.Array
) -> jax.Array | None:
    """Where the artificial stress acts (N,) in [0, 1], or None (everywhere, the paper's form).

    `Model.artificial_stress_where`: "all" (None); "tension" (default): the tensile instability
    lives where particles are pulled apart, so the weight is 1 where the mean stress
    I1 = s_xx + s_yy + s_zz of the weakened stress sigma_eff (N, 4) Pa is tensile, and ramps in
    with the Grady-Kipp damage D = damage_cbrt^3 up to 1 at D = 0.5 (a tensile-failed particle);
    an intact particle in compression gets none. Smooth twin: step(I1 / c0) and a soft clip.
    """
    if model.artificial_stress_where == "all":
        return None
    i1 = sigma_eff[:, XX] + sigma_eff[:, YY] + sigma_eff[:, ZZ]
    tensile = smooth.step(i1 / params.cohesion_pa, model.sharpness)
    if not model.damage:
        return tensile
    damaged = smooth.clip01(damage_cbrt**3 / AS_FULL_DAMAGE, model.sharpness)
    return jnp.maximum(tensile, damaged)


def _mass_sum(mass, idx, fx, fy) -> jax.Array:
    m_j = take(mass, idx)
    return jnp.stack([_sum_k(m_j * fx), _sum_k(m_j * fy)], axis=-1)


def stress_columns(model: Model, params: Params, idx: jax.Array, v: jax.Array, rho: jax.Array,
                   sigma_eff: jax.Array, as_weight: jax.Array | None = None) -> tuple:
    """What the momentum passes share: (s_over (N, 3) sigma / rho^2, R (N, 3) artificial
    stress or None, s_i (3 x (N,)), R_i (3 x (N,)) or None, R_j (3 x (N, K)) or None,
    v_x, v_y (N, K) of the neighbours `idx` (N, K))."""
    s_over, R = _stress_terms(model, params, rho, sigma_eff, as_weight)
    s_i = [s_over[:, c] for c in range(3)]
    R_i = R_j = None
    if R is not None:
        R_i, R_j = [R[:, c] for c in range(3)], _columns(R, idx)
    vx, vy = _columns(v, idx)
    return s_over, R, s_i, R_i, R_j, vx, vy


@jax.named_call
def acceleration(
    model: Model,
    params: Params,
    pairs: Pairs,
    v: jax.Array,
    rho: jax.Array,
    mass: jax.Array,
    sigma_eff: jax.Array,
    as_weight: jax.Array | None = None,
) -> jax.Array:
    """Internal acceleration (N, 2), m/s^2 (eq. 15), without contact forces; `as_weight` (N,)
    scales each particle's artificial stress (`artificial_stress_weight`; None: 1)."""
    p = pairs
    s_over, R, s_i, R_i, R_j, vx, vy = stress_columns(model, params, p.idx, v, rho, sigma_eff,
                                                      as_weight)
    fx, fy = _pair_force(
        model, params, s_i, _columns(s_over, p.idx), R_i, R_j, p.w, p.gx, p.gy,
        v[:, 0:1] - vx, v[:, 1:2] - vy, p.rx, p.ry, p.r, rho, take(rho, p.idx),
    )
    return _mass_sum(mass, p.idx, fx, fy)


@jax.named_call
def ghost_acceleration(
    model: Model,
    params: Params,
    ghosts: Ghosts,
    v: jax.Array,
    rho: jax.Array,
    mass: jax.Array,
    sigma_eff: jax.Array,
    as_weight: jax.Array | None = None,
) -> jax.Array:
    """Acceleration (N, 2), m/s^2, of each particle from the mirror images of its neighbours and
    of itself across its platen: the same pair terms as `acceleration`, with mirrored stress
    (xy sign flipped) and velocity. Times the mass it is the platen force on the particle.
    Computed on the ghost rows only (the band near the platens), zero elsewhere."""
    g, rows = ghosts, ghosts.at_rows
    s_over, R = _stress_terms(model, params, rho, sigma_eff, as_weight)
    s_i = [rows(s_over[:, c]) for c in range(3)]
    sxx, syy, sxy = _columns(s_over, g.idx)
    s_j = [sxx, syy, -sxy]  # the xy component flips in the mirror
    R_i = R_j = None
    if R is not None:
        R_i = [rows(R[:, c]) for c in range(3)]
        rxx, ryy, rxy = _columns(R, g.idx)
        R_j = [rxx, ryy, -rxy]
    vx, vy = _ghost_v(v, g)
    vi = rows(v)
    fx, fy = _pair_force(
        model, params, s_i, s_j, R_i, R_j, g.w, g.gx, g.gy, vi[:, 0:1] - vx, vi[:, 1:2] - vy,
        g.rx, g.ry, g.r, rows(rho), take(rho, g.idx),
    )
    return g.to_particles(_mass_sum(mass, g.idx, fx, fy))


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

    def sums(idx, w, vxj, vyj, vi, rho_i):
        a = take(mass, idx) / (0.5 * (rho_i[:, None] + take(rho, idx))) * w
        return jnp.stack([_sum_k(a * (vi[:, 0:1] - vxj)), _sum_k(a * (vi[:, 1:2] - vyj))], -1)

    dv = sums(pairs.idx, pairs.w, *_columns(v, pairs.idx), v, rho)
    if ghosts is not None:
        g = ghosts
        dv = dv + g.to_particles(sums(g.idx, g.w, *_ghost_v(v, g), g.at_rows(v), g.at_rows(rho)))
    return -eps * dv
