"""Mixed failure: Grady-Kipp tensile damage coupled with Drucker-Prager shear plasticity.

The stored stress is the MATRIX (undamaged) stress sigma_m; the momentum equation sees the
damage-weakened stress sigma_eff = weaken(sigma_m, D). One step of `constitutive_update`:

1. elastic trial    sigma_m* = sigma_m + dt * jaumann_rate(sigma_m, grad_v)
2. damage           D^(1/3) += dt * rate(local_tensile_strain(sigma_m)), at most 1
3. weakening        sigma_eff* = weaken(sigma_m*, D)
4. DP return        F on sigma_eff* (with the weakened moduli); the deviator scale r and the
                    dilatancy shift are applied to sigma_m ('cap' caps the matrix mean first)
5. output           sigma_eff = weaken(sigma_m_new, D)

Step 2 is explicit, like the cohesion of step 4 (from the current eps_p): the local strain is
that of the stored, admissible matrix stress at the start of the step, not of the elastic trial.
During plastic flow the trial overshoots the yield surface by ~ (K + 4G/3) |d eps| per step, and
that overshoot, not the material, would drive tensile damage (docs/materials.md).

Shapes: N particles, stress (N, 4) = (xx, yy, xy, zz) Pa tension positive, scalars per particle
(N,), grad_v (N, 2, 2) with grad_v[:, a, b] = d v_a / d x_b (1/s), dt (s).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rocksph_jax.sph import smooth
from rocksph_jax.sph.gather import materialise
from rocksph_jax.sph.materials import flaws
from rocksph_jax.sph.materials.drucker_prager import return_factors, switch_scale_pa, xi
from rocksph_jax.sph.materials.elastic import compose, deviator, invariants, jaumann_rate, safe_sqrt
from rocksph_jax.sph.materials.grady_kipp import damage_cbrt_rate, local_tensile_strain
from rocksph_jax.sph.state import FAIL_NONE, FAIL_SHEAR, FAIL_TENSILE, Model, Params

__all__ = [
    "TENSILE_FAIL_DAMAGE",
    "SHEAR_FAIL_FRACTION",
    "mean_weight",
    "weaken",
    "constitutive_update",
    "damage_diagnostic",
]

TENSILE_FAIL_DAMAGE = 0.5  # fail_mode 1 when D first reaches this
SHEAR_FAIL_FRACTION = 0.5  # fail_mode 2 when eps_p first reaches this * softening_threshold


def mean_weight(
    mean: jax.Array,
    damage: jax.Array,
    sharpness: float | None = None,
    stress_scale_pa: jax.Array | float = 1e6,
) -> jax.Array:
    """Factor w_p = 1 - D [p > 0] on the mean stress p (Pa) (smooth: step(p / scale))."""
    return 1.0 - damage * smooth.step(mean / stress_scale_pa, sharpness)


@jax.named_call
def weaken(
    sigma_m: jax.Array,
    damage: jax.Array,
    sharpness: float | None = None,
    *,
    stress_scale_pa: jax.Array | float = 1e6,
) -> jax.Array:
    """Damage-weakened stress (Benz and Asphaug 1995), (..., 4) Pa; damage D (...,) in [0, 1].

    The deviator is scaled by (1 - D); a tensile mean stress by (1 - D); a compressive mean
    stress is carried in full (crushed rock still bears load): p_eff = p (1 - D [p > 0]). The
    smooth twin replaces [p > 0] by step(p / stress_scale_pa), which keeps p_eff(0) = 0.
    """
    mean, s = deviator(sigma_m)
    w_p = mean_weight(mean, damage, sharpness, stress_scale_pa)
    return compose(w_p * mean, (1.0 - damage)[..., None] * s)


def _plastic(
    model: Model, params: Params, trial: jax.Array, eps_p: jax.Array, damage: jax.Array | None
) -> tuple[jax.Array, jax.Array]:
    """Step 4: DP return of the weakened trial stress, applied to the matrix stress."""
    mean, s = deviator(trial)
    _, j2 = invariants(trial)
    if damage is None:
        w_s, w_p = 1.0, 1.0
    else:
        w_s = 1.0 - damage
        w_p = mean_weight(mean, damage, model.sharpness, switch_scale_pa(params))
    i1_new, r, d_lambda = return_factors(
        3.0 * mean,
        safe_sqrt(j2),
        eps_p,
        params,
        tension=model.tension,
        sharpness=model.sharpness,
        dev_weight=w_s,
        mean_weight=w_p,
    )
    # one buffer for the factors: XLA would otherwise recompute the return for each component
    i1_new, r = materialise(jnp.stack([i1_new, r], axis=-1)).T
    sigma_new = compose(i1_new / 3.0, r[..., None] * s)
    return sigma_new, eps_p + xi(params.friction_angle_rad) * d_lambda


@jax.named_call
def constitutive_update(
    model: Model,
    params: Params,
    sigma: jax.Array,
    eps_p: jax.Array,
    damage_cbrt: jax.Array,
    fail_mode: jax.Array,
    grad_v: jax.Array,
    dt: jax.Array | float,
    eps_drive: jax.Array | None = None,
    flaw_log_draw: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """One constitutive step: (sigma_new, sigma_eff, eps_p_new, damage_cbrt_new, fail_mode_new).

    sigma (N, 4) matrix stress Pa; eps_p (N,); damage_cbrt (N,) = D^(1/3); fail_mode (N,) int32;
    grad_v (N, 2, 2) 1/s; dt scalar s. sigma_eff (N, 4) is the weakened stress for the momentum
    equation (= sigma_new without damage). Physics off in `model` is not traced. fail_mode: 1
    when D >= 0.5 first, 2 when eps_p >= 0.5 eps_t first (1 wins a tie); never overwritten.
    eps_drive (N,): the tensile strain that drives the damage (the non-local average of
    `regularisation.nonlocal_strain`); None: the local strain of sigma (the paper's form).
    With `model.heterogeneity = "weibull"` the damage rate is that of each particle's flaw
    (`flaws.damage_cbrt_rate`, its draws `flaw_log_draw` (N,)) instead of eq. 24.
    """
    trial = materialise(
        sigma + dt * jaumann_rate(sigma, grad_v, params.bulk_modulus_pa, params.shear_modulus_pa)
    )
    damage = None
    if model.damage:
        eps = local_tensile_strain(sigma, params) if eps_drive is None else eps_drive
        if model.heterogeneity == "weibull":
            if flaw_log_draw is None:
                raise ValueError("material.heterogeneity = 'weibull' needs the flaw draws: "
                                 "allowed with State.flaw_log_draw (initial_state(seed=...))")
            rate = flaws.damage_cbrt_rate(eps, flaw_log_draw, params, model)
        else:
            rate = damage_cbrt_rate(eps, params, model.sharpness)
        damage_cbrt = jnp.minimum(damage_cbrt + dt * rate, 1.0)
        damage = materialise(damage_cbrt**3)
    if model.plasticity:
        sigma_new, eps_p_new = _plastic(model, params, trial, eps_p, damage)
    else:
        sigma_new, eps_p_new = trial, eps_p
    sigma_eff = sigma_new
    new_mode = jnp.full_like(fail_mode, FAIL_NONE)
    if model.plasticity:
        sheared = eps_p_new >= SHEAR_FAIL_FRACTION * params.softening_threshold
        new_mode = jnp.where(sheared, FAIL_SHEAR, new_mode)
    if model.damage:
        scale = switch_scale_pa(params)
        sigma_eff = weaken(sigma_new, damage, model.sharpness, stress_scale_pa=scale)
        new_mode = jnp.where(damage >= TENSILE_FAIL_DAMAGE, FAIL_TENSILE, new_mode)
    fail_mode_new = jnp.where(fail_mode != FAIL_NONE, fail_mode, new_mode).astype(fail_mode.dtype)
    return sigma_new, sigma_eff, eps_p_new, damage_cbrt, fail_mode_new


def damage_diagnostic(eps_p: jax.Array, damage: jax.Array) -> jax.Array:
    """Combined damage for pictures, min(1, eps_p / max(eps_p) + D) (corrected eq. 26), (N,).

    The eps_p term is 0 where no particle has yielded (max eps_p = 0). Never fed back.
    """
    top = jnp.max(eps_p)
    ok = top > 0
    ratio = jnp.where(ok, eps_p / jnp.where(ok, top, 1.0), 0.0)
    return jnp.minimum(1.0, ratio + damage)
