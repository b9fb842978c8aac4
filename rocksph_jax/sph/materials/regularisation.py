"""Non-local tensile strain for Grady-Kipp damage: a length scale l_c that does not follow dx.

Why. The wing cracks of a flawed specimen are one particle wide, and the Grady-Kipp rate of
eq. 24 reads the local tensile strain of one particle. At a crack tip the elastic field is
singular (sigma ~ K / sqrt(2 pi r)) and the tip particle samples it at r ~ dx / 2, so its strain
grows as dx^(-1/2): at a finer dx the tip particle fails at a lower applied stress and the cracks
run earlier, and the peak falls (docs/convergence.md, "Why the peak falls with dx").

What. With `Model.damage_length_m` = l_c > 0 the strain that drives the damage is the strain of
the stress each particle carries, (1 - D) eps_+ with eps_+ = max(sigma_1, 0) / E of the matrix
stress, averaged over a fixed physical length l_c and divided by the particle's own (1 - D). The
average is built from n passes of the normalised (Shepard) kernel average over each particle's
neighbours and itself,

    S[e]_i = (W_0 V_i e_i + sum_j W_ij V_j e_j) / (W_0 V_i + sum_j W_ij V_j),   V = m / rho,

which widens the averaging like a diffusion: after n passes its variance is (n + 1) times that
of one kernel, counting the kernel average the strain already carries through the velocity
gradient. n is fixed by (n + 1) h^2 = l_c^2:

    n = max(0, round(l_c^2 / h^2 - 1)),     eps_drive = S^n[(1 - D) eps_+] / (1 - D)

so the averaging length is about l_c wherever h <= l_c / sqrt(2); where the kernel is wider
(coarse dx) no pass is made and the local law runs unchanged. With h = 1.3 dx, l_c = 1.84 mm
gives 1 pass at dx 1 mm and 7 at dx 0.5 mm (none at dx 2 mm); l_c = 0.9 mm none at dx 1 mm, 1
at 0.5 mm. The carried strain, not the matrix strain, is averaged because a failed particle's
matrix strain grows without bound as its crack opens and would push its intact neighbours to
fail (the crack would spread); a particle with D = 1 adds nothing.

The damage update itself (eq. 24 and its explicit step) is unchanged: only its strain argument
is averaged. l_c = 0 (`model.damage_length_mm = 0`, the default) is the paper's local form.
Measurements, and what l_c above the flaw-tip radius does to crack initiation: docs/failure.md
and docs/convergence.md.

Shapes: N particles, K neighbour slots; idx, w (N, K) with w = 0 on padded slots; scalars (N,).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rocksph_jax.sph import kernels
from rocksph_jax.sph.gather import take

__all__ = ["smoothing_passes", "kernel_average", "nonlocal_strain"]


def smoothing_passes(damage_length_m: float, h_m: float) -> int:
    """Number n of kernel-average passes with (n + 1) h^2 = l_c^2 (0 when l_c <= h or l_c = 0).

    damage_length_m l_c (m) and h_m the smoothing length h (m), both static floats.
    """
    if damage_length_m <= 0.0:
        return 0
    return max(0, round((damage_length_m / h_m) ** 2 - 1.0))


def kernel_average(
    e: jax.Array, idx: jax.Array, w: jax.Array, volume: jax.Array, w_self: jax.Array | float
) -> jax.Array:
    """One Shepard pass S[e] (N,): kernel average of e (N,) over each particle and its neighbours.

    idx, w (N, K) neighbour indices and kernel values W_ij (1/m^2, 0 on padded slots);
    volume (N,) V = m / rho (m^2 per unit thickness); w_self = W(0, h) (1/m^2).
    """
    vw = take(volume, idx) * w
    num = w_self * volume * e + jnp.sum(vw * take(e, idx), axis=1)
    den = w_self * volume + jnp.sum(vw, axis=1)
    return num / den


@jax.named_call
def nonlocal_strain(
    eps_plus: jax.Array,
    damage: jax.Array,
    idx: jax.Array,
    w: jax.Array,
    volume: jax.Array,
    h_m: float,
    damage_length_m: float,
) -> jax.Array:
    """eps_drive = S^n[(1 - D) eps_plus] / (1 - D) (N,), n = `smoothing_passes(l_c, h)`.

    eps_plus (N,) the local (matrix) tensile strain max(sigma_1, 0) / E (dimensionless); damage
    D (N,) in [0, 1]; idx, w (N, K) and volume (N,) as in `kernel_average`. n = 0 returns
    eps_plus unchanged. (1 - D) eps_plus is the strain of the stress the particle carries
    (1 - D <= 1e-6 is held at 1e-6 in the division).
    """
    n = smoothing_passes(damage_length_m, h_m)
    if n == 0:
        return eps_plus
    keep = 1.0 - damage
    w_self = kernels.w(jnp.zeros((), eps_plus.dtype), h_m)
    e = keep * eps_plus
    for _ in range(n):
        e = kernel_average(e, idx, w, volume, w_self)
    return e / jnp.maximum(keep, 1e-6)
