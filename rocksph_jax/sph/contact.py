"""Rigid loading platens as analytic planes (paper eqs. 27-28; docs/platens.md).

Bottom platen: the plane y = 0, fixed. Top platen: the plane y = H - d(t), d the downward
platen displacement (`loading.platen_displacement`). A particle's gap to a plane is measured from
its centre minus the stand-off d0 = dx/2; penetration delta = max(0, -gap) (smooth twin: softplus
in units of dx). Normal force (1 - chi) 2 m delta / dt^2 along the plane normal. Friction acts on
the tangential slip velocity v_t of the particle relative to the platen (the platens do not move
sideways, so v_t = v_x) and on the other tangential forces f_o on it (internal and mirror):

    f_stick = -(m v_t / dt + f_o)            the force that stops the slip over this step
    f_t = clip(f_stick, -mu |f_n|, mu |f_n|)

Coulomb's law in its explicit return-mapping form: the particle sticks while the force needed to
stop it is below mu |f_n|, and slides with |f_t| = mu |f_n| otherwise, so the tangential impulse
of a step is bounded by mu |f_n| dt whatever dt (docs/platens.md). The paper's eq. 27 gives the
magnitude and leaves out the direction. Forces per unit thickness (N/m); masses kg/m.

Mirror (ghost) boundary (`Model.platen_boundary = "ghost"`, the default; docs/platens.md). A
particle near a platen has a one-sided kernel: with the penalty alone the rows in contact carry
~25 % more axial stress than the interior and decide the intact strength. `ghost_pairs` completes
the kernel of each particle i near its platen (the nearer one) with the mirror images, across the
platen plane, of its neighbours j and of itself: position mirrored, stress mirrored (xy sign
flipped), velocity mirrored (normal component about the platen velocity, tangential unchanged:
free slip; friction is the separate tangential force below). Mirror distance >= real distance
for particles on the same side, so the neighbour table already holds every image within 2h. A
ghost pair (i, j') is active while i and j are both in compressive contact: sigma_yy <= 0 at the
start of the step (a particle at rest touching the plane is in contact), centre inside the plane,
and some particle of the neighbourhood within d0 + `GHOST_CONTACT_GAP` dx of the plane
(unilateral: a particle that goes tensile or moves away is released). The platen force on i is
the momentum exchange with its ghosts (`physics.ghost_acceleration`); the reactions are their
sums, and their compressive normal part carries the friction. The penalty stays as a backstop
at d0 `GHOST_BACKSTOP` (the loaded contact row sits at d0 (1 - eps_yy), where it is idle).

The ghost rows are those of a band of at most M = `ghost_band_capacity` particles within 2h of
a plane, re-selected every step (`Model.ghost_band`); the band's sums are gathered back to the N
particles (`Ghosts.to_particles`), and its overflow sets `nbrs.overflow` (integrate.step).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from rocksph_jax.sph import kernels, smooth
from rocksph_jax.sph.gather import materialise, take
from rocksph_jax.sph.loading import platen_displacement, platen_velocity
from rocksph_jax.sph.state import YY, Model, Params

__all__ = [
    "PlatenForces",
    "platen_forces",
    "Ghosts",
    "ghost_pairs",
    "ghost_band_capacity",
]

# A neighbourhood is in contact while its particle nearest the plane is within the stand-off
# plus this fraction of dx (the contact row sits at the stand-off d0 = dx / 2).
GHOST_CONTACT_GAP = 0.1
# With ghosts the penalty is a backstop only: it acts once a particle centre is closer to the
# plane than this fraction of the stand-off (the contact row sits at d0 (1 - eps_yy) when loaded).
GHOST_BACKSTOP = 0.5


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PlatenForces:
    """force (N, 2) on the particles (N/m); top_n, bottom_n: () compressive reactions (N/m);
    top_t, bottom_t: () tangential reactions (N/m) on the platens."""

    force: jax.Array
    top_n: jax.Array
    bottom_n: jax.Array
    top_t: jax.Array
    bottom_t: jax.Array


def _penetration(gap: jax.Array, dx: float, sharpness: float | None) -> jax.Array:
    return smooth.relu(-gap / dx, sharpness) * dx


def _friction(
    fn: jax.Array,
    vt: jax.Array,
    f_other: jax.Array,
    mass: jax.Array,
    mu: jax.Array,
    dt: jax.Array,
    model: Model,
) -> jax.Array:
    """Coulomb friction (N,) N/m: the stick force -(m v_t / dt + f_other), which brings the
    half-step velocity of the next step to rest on the platen, clipped to mu fn (fn >= 0, N/m).
    vt (N,) the slip velocity relative to the platen (m/s), f_other (N,) the other tangential
    forces on the particle (N/m). Smooth twin: p-norm soft minimum of the magnitudes and a tanh
    of the direction, in units of the force that stops `friction_slip_velocity_m_s` in a step."""
    stick = -(mass * vt / dt + f_other)
    bound = mu * fn
    if model.sharpness is None:
        return jnp.clip(stick, -bound, bound)
    scale = mass * model.friction_slip_velocity_m_s / dt
    mag = smooth.minimum_nonneg(bound, jnp.abs(stick), model.sharpness)
    return mag * jnp.tanh(stick / scale)


@jax.named_call
def platen_forces(
    model: Model,
    params: Params,
    pos: jax.Array,
    v: jax.Array,
    mass: jax.Array,
    time_s: jax.Array,
    ghost_force: jax.Array | None = None,
    ghost_top: jax.Array | None = None,
    other_force: jax.Array | None = None,
) -> PlatenForces:
    """Contact forces of both platens on particles at `pos` (N, 2) with velocities `v` (N, 2).

    With the ghost boundary, `ghost_force` (N, 2) is the force of the mirror images on each
    particle (N/m) and `ghost_top` (N,) bool says which platen it belongs to: it is added to the
    penalty, counted in the reactions, and its compressive normal part carries the friction.
    `other_force` (N, 2) the internal (non-platen) force on each particle (N/m), which the
    stick force of the friction balances; None: zero (a check of the state's friction alone).
    """
    dt = params.dt_s
    d0 = model.standoff_m * (1.0 if ghost_force is None else GHOST_BACKSTOP)
    y = pos[:, 1]
    top_y = model.height_m - platen_displacement(
        time_s, params.platen_speed_m_s, params.ramp_time_s
    )
    k = (1.0 - params.contact_chi) * 2.0 * mass / (dt * dt)
    fn_bot = k * _penetration(y - d0, model.dx_m, model.sharpness)
    fn_top = k * _penetration(top_y - y - d0, model.dx_m, model.sharpness)
    zero = jnp.zeros_like(y)
    gx_bot = gx_top = gn_bot = gn_top = zero
    if ghost_force is not None:
        gx_top = jnp.where(ghost_top, ghost_force[:, 0], 0.0)
        gx_bot = jnp.where(ghost_top, 0.0, ghost_force[:, 0])
        gn_top = jnp.where(ghost_top, -ghost_force[:, 1], 0.0)
        gn_bot = jnp.where(ghost_top, 0.0, ghost_force[:, 1])
    fx = gx_bot + gx_top
    top_t, bottom_t = -jnp.sum(gx_top), -jnp.sum(gx_bot)
    if model.friction:
        # the compressive normal force of each particle carries Coulomb friction
        scale = params.cohesion_pa * model.dx_m  # natural force scale (N/m) of the switch
        # (only where a mirror force acts: the smooth relu of a zero force is not zero)
        press_bot = fn_bot + jnp.where(
            gn_bot != 0, smooth.relu(gn_bot / scale, model.sharpness) * scale, 0.0)
        press_top = fn_top + jnp.where(
            gn_top != 0, smooth.relu(gn_top / scale, model.sharpness) * scale, 0.0)
        f_other = fx if other_force is None else fx + other_force[:, 0]
        # one stick force per particle (a particle touches one platen; the split between the
        # two reactions follows the normal forces)
        press = press_bot + press_top
        ft = _friction(press, v[:, 0], f_other, mass, params.platen_friction, dt, model)
        pressed = smooth.divisible(press)  # a softplus tail (~1e-261) is not pressed
        share_top = jnp.where(pressed, press_top / jnp.where(pressed, press, 1.0), 0.0)
        ft_top, ft_bot = ft * share_top, ft * (1.0 - share_top)
        fx = fx + ft_bot + ft_top
        top_t, bottom_t = top_t - jnp.sum(ft_top), bottom_t - jnp.sum(ft_bot)
    force = jnp.stack([fx, (fn_bot + gn_bot) - (fn_top + gn_top)], axis=-1)
    return PlatenForces(force, jnp.sum(fn_top + gn_top), jnp.sum(fn_bot + gn_bot), top_t, bottom_t)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Ghosts:
    """Mirror images of each ghost row's neighbours (K slots, the table's idx) and of itself
    (slot K) across the plane of its nearer platen.

    The table has one row per particle of `rows` (M,): the band of particles near the platens
    (`ghost_band`), or, with rows = None, every particle (M = N, the reference path).
    idx (M, K+1); rx, ry (M, K+1) = x_i - x_ghost (m); r (M, K+1) the distance (m), 3h on
    inactive slots; w and gx, gy (M, K+1) kernel and grad_i W already multiplied by the pair's
    contact gate (0 on padded, out-of-contact and out-of-range slots);
    wall_vy (M,) the y velocity of i's platen (m/s); top (M,) bool, i's platen is the top one;
    gate (M,) i's contact gate in [0, 1].
    back (N,) int: each particle's row in the table, M (a zero row, see `to_particles`) for the
    particles outside the band; overflow () bool: the band had more than M particles (None
    without a band).
    """

    idx: jax.Array
    rx: jax.Array
    ry: jax.Array
    r: jax.Array
    w: jax.Array
    gx: jax.Array
    gy: jax.Array
    wall_vy: jax.Array
    top: jax.Array
    gate: jax.Array
    rows: jax.Array | None = None
    back: jax.Array | None = None
    overflow: jax.Array | None = None

    def at_rows(self, a: jax.Array) -> jax.Array:
        """The per-particle array a (N, ...) at the ghost rows (M, ...)."""
        return a if self.rows is None else take(a, self.rows)

    def to_particles(self, a: jax.Array) -> jax.Array:
        """Per-row results a (M, ...) back to the particles (N, ...), zero outside the band
        (gather-only: a zero row is appended and `back` points there)."""
        if self.back is None:
            return a
        ext = jnp.concatenate([a, jnp.zeros((1,) + a.shape[1:], a.dtype)], axis=0)
        return take(ext, self.back)


# A particle whose centre is farther than 2h + this fraction of dx from both planes has no
# ghost pair within the kernel support (float margin; the band is re-selected every step).
GHOST_BAND_MARGIN = 0.1


def ghost_band_capacity(model: Model) -> int:
    """Number M of ghost rows (capped at N where used): `Model.ghost_capacity`, or from the
    geometry: 2 platens x 1.25 x the lattice columns x (the lattice rows within 2h + margin,
    plus one), rounded up to a multiple of 8. At dx 1 mm on 50 x 100 mm: 504 of 5000 particles
    (the lattice has 300 within 2h)."""
    if model.ghost_capacity is not None:
        return int(model.ghost_capacity)
    cols = math.ceil(model.width_m / model.dx_m - 1e-9)
    rows = math.ceil((2.0 * model.h_m) / model.dx_m + GHOST_BAND_MARGIN) + 1
    m = 2 * math.ceil(1.25 * cols) * rows
    return 8 * math.ceil(m / 8)


def _band(model: Model, g_bot: jax.Array, g_top: jax.Array, capacity: int):
    """Rows (M,) and back map (N,) of the particles that can have a ghost pair: centre within
    2h + margin of its nearer plane, lowered by the deepest penetration of any particle into a
    plane (a pair needs g_i + g_j < 2h and, with hard gates, g_j > 0; the smooth gates admit
    g_j < 0). Compaction by a cumsum and one scatter of the particle numbers to their ranks
    (ranks past M dropped; a binary search, `searchsorted`, cost ~4 % of the step in 13 loop
    iterations of small kernels). Returns (rows, back, overflow)."""
    n = g_bot.shape[0]
    m = min(capacity, n)
    floor = jnp.zeros((), g_bot.dtype)
    if model.sharpness is not None:
        floor = jnp.minimum(jnp.minimum(jnp.min(g_bot), jnp.min(g_top)), floor)
    reach = 2.0 * model.h_m + GHOST_BAND_MARGIN * model.dx_m
    near = jnp.minimum(g_bot, g_top) < reach - floor
    pos = jnp.cumsum(near, dtype=jnp.int32)  # 1-based rank of each band particle
    back = jnp.where(near & (pos <= m), pos - 1, m)
    # unused rows: a real particle (the last), ignored
    rows = jnp.full((m,), n - 1, jnp.int32).at[jnp.where(near, pos - 1, m)].set(
        jnp.arange(n, dtype=jnp.int32), mode="drop")
    # `back` in its own buffer: else the gaps, the cumsum and this select are recomputed
    # inside each of the ~13 gathers that map the band's sums back (in one trace 0.5 of 2.9 ms
    # of the forward step's kernel time; measured effect: the Jacobian 8-11 % faster)
    return rows, materialise(back.astype(jnp.int32)), pos[-1] > m


def _compressive(x: jax.Array, sharpness: float | None) -> jax.Array:
    """[x >= 0] for x = -sigma_yy / c0: a particle at rest (sigma = 0) touching the plane is in
    contact, so the ghosts carry the load from the first step, and any tension releases it.
    Smooth twin: sigmoid(s x + 2), ~0.9 at rest."""
    if sharpness is None:
        return (x >= 0).astype(x.dtype)
    return jax.nn.sigmoid(sharpness * x + 2.0)


def _gaps(model: Model, params: Params, X0: jax.Array, u: jax.Array, time_s: jax.Array):
    """Distances of the particle centres from the bottom and top planes (N,), inward positive,
    formed from X0 and u separately so float32 keeps its digits near the top platen."""
    d = platen_displacement(time_s, params.platen_speed_m_s, params.ramp_time_s)
    bottom = X0[:, 1] + u[:, 1]
    top = (model.height_m - X0[:, 1]) - (u[:, 1] + d)
    return bottom, top


@jax.named_call
def ghost_pairs(
    model: Model,
    params: Params,
    X0: jax.Array,
    u: jax.Array,
    idx: jax.Array,
    mask: jax.Array,
    rx: jax.Array,
    sigma: jax.Array,
    time_s: jax.Array,
    band: bool = False,
) -> Ghosts:
    """Ghost geometry and contact gates for the step (see the module docstring).

    idx, mask (N, K) the neighbour table, rx (N, K) the x components of the real pair vectors
    x_i - x_j (the mirror keeps them; `physics.Pairs.rx`), sigma (N, 4) the
    stress at the start of the step (decides compressive contact), time_s the current time.
    With `band`, only the M = `ghost_band_capacity` particles nearest the platens get a ghost
    row (selected here, every step, from the current gaps; `Ghosts.overflow` when more are
    near); the others have no ghost pair within 2h, so the result is that of band = False
    (one row per particle) to round-off.
    """
    n = X0.shape[0]
    h, dx = model.h_m, model.dx_m
    dtype = X0.dtype
    g_bot, g_top = _gaps(model, params, X0, u, time_s)
    rows = back = overflow = None
    if band:
        rows, back, overflow = _band(model, g_bot, g_top, ghost_band_capacity(model))
        idx, mask, rx, sigma = idx[rows], mask[rows], rx[rows], take(sigma, rows)
        self_idx = rows
        gb_i, gt_i = take(g_bot, rows), take(g_top, rows)
    else:
        self_idx = jnp.arange(n, dtype=idx.dtype)
        gb_i, gt_i = g_bot, g_top
    m = idx.shape[0]
    top = gt_i < gb_i
    g_i = jnp.where(top, gt_i, gb_i)
    g_j = jnp.where(top[:, None], take(g_top, idx), take(g_bot, idx))  # j's gap to i's platen
    side = jnp.where(top, -1.0, 1.0).astype(dtype)  # sign of (x_i - x_ghost)_y

    # contact gate of each particle: compressive normal stress, inside the plane, and the
    # neighbourhood touching the plane
    sharp = model.sharpness
    g_near = jnp.minimum(g_i, jnp.min(jnp.where(mask, g_j, jnp.inf), axis=1))
    reach = (model.standoff_m + GHOST_CONTACT_GAP * dx - g_near) / dx
    gate = (
        _compressive(-sigma[:, YY] / params.cohesion_pa, sharp)
        * smooth.step(g_i / dx, sharp)
        * smooth.step(reach, sharp)
    )

    if band:
        # a neighbour j outside the band is beyond 2h of the plane: its pairs are out of range
        # whatever its gate, so gate 0 (the zero row) gives the same weights
        gate_all = jnp.concatenate([gate, jnp.zeros((1,), gate.dtype)])
        gate_nb = take(gate_all, back[idx])
    else:
        gate_nb = take(gate, idx)
    idx_g = jnp.concatenate([idx, self_idx[:, None].astype(idx.dtype)], axis=1)
    gate_j = jnp.concatenate([jnp.where(mask, gate_nb, 0.0), gate[:, None]], axis=1)
    pair_gate = gate[:, None] * gate_j  # (M, K+1)
    gsum = jnp.concatenate([g_i[:, None] + g_j, 2.0 * g_i[:, None]], axis=1)
    rx = jnp.concatenate([rx, jnp.zeros((m, 1), dtype)], axis=1)
    ry = side[:, None] * gsum
    r2 = rx * rx + gsum * gsum
    ok = (pair_gate > 0) & (gsum > 0) & (r2 < 4.0 * h * h)
    r, w, gx, gy = kernels.pair_terms(r2, ok, h, rx, ry)
    w, gx, gy = pair_gate * w, pair_gate * gx, pair_gate * gy
    speed = platen_velocity(time_s, params.platen_speed_m_s, params.ramp_time_s)
    wall_vy = jnp.where(top, -speed, jnp.zeros_like(speed)).astype(dtype)
    return Ghosts(idx_g, rx, ry, r, w, gx, gy, wall_vy, top, gate, rows, back, overflow)
