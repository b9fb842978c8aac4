"""The three objects a simulation is made of: static `Model`, traced `Params`, carried `State`.

* `Model` is a frozen, hashable dataclass: which physics a scene needs, the geometry that fixes
  array shapes, switch sharpness and dtype. Changing it recompiles; physics switched off here is
  not traced at all.
* `Params` is a pytree of scalar array leaves in SI units (Pa, rad, m/s, s). Any of them can be
  differentiated (`jax.grad`, `jax.jacfwd`) or batched (`jax.vmap`) without recompiling.
* `State` is the scan carry: per-particle arrays of shape (N, ...) plus a few scalars.

Sign convention inside the library: tension positive. Stress is stored as (N, 4) with columns
(sigma_xx, sigma_yy, sigma_xy, sigma_zz); sigma_zz is the plane-strain out-of-plane stress.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import jax
import jax.numpy as jnp

from rocksph_jax.sph.neighbours import NeighbourList

__all__ = ["Model", "Params", "State", "XX", "YY", "XY", "ZZ"]

XX, YY, XY, ZZ = 0, 1, 2, 3

FAIL_NONE, FAIL_TENSILE, FAIL_SHEAR = 0, 1, 2


def _check(cond: bool, field: str, allowed: str, value: object) -> None:
    if not cond:
        raise ValueError(f"{field} = {value!r} is out of range: allowed {allowed}")


@dataclasses.dataclass(frozen=True)
class Model:
    """Static configuration (hashable; part of the jit cache key).

    `platen_boundary`: "ghost" (default) completes the kernel of particles near a platen with
    their mirror images across the platen plane while in compressive contact (docs/platens.md),
    with the penalty as a backstop; "penalty" is the plain penalty contact of eq. 28, whose
    one-sided kernel overloads the platen rows by ~25 %. `ghost_band` (default) computes the
    ghosts for a band of `ghost_capacity` particles near the platens only, selected every step
    (None: from the geometry, `contact.ghost_band_capacity`; more near particles set
    `nbrs.overflow`); False runs the ghost pass over every particle (the reference; same
    results to round-off, about twice the step cost).

    `damage_length_m` l_c > 0 drives the Grady-Kipp damage by the tensile strain averaged over
    l_c instead of the particle's own (`materials.regularisation`); 0 is the paper's local form.

    Geometry in metres. `sharpness=None` selects the hard switches of the paper; a positive float
    selects smooth twins (softplus / sigmoid / tanh) whose width is `1/sharpness` in the natural
    scale of each switch, for differentiable runs. Larger is closer to hard.
    """

    width_m: float
    height_m: float
    dx_m: float
    h_over_dx: float = 1.3
    plasticity: bool = True
    damage: bool = True
    friction: bool = True
    artificial_stress: bool = True
    xsph: bool = True
    platens: bool = True
    gradient_correction: bool = True
    platen_boundary: Literal["ghost", "penalty"] = "ghost"
    ghost_band: bool = True
    ghost_capacity: int | None = None
    tension: Literal["paper", "cap"] = "paper"
    heterogeneity: Literal["none", "weibull"] = "none"
    artificial_stress_where: Literal["tension", "all"] = "tension"
    damage_length_m: float = 0.0
    sharpness: float | None = None
    dtype: Literal["float32", "float64"] = "float32"
    neighbour_capacity: int = 32
    cell_capacity: int = 12
    skin_over_dx: float = 0.1  # the case default (numerics.skin_over_dx)
    record_every: int = 20  # the case default (numerics.record_every)
    friction_slip_velocity_m_s: float = 1e-3
    grid_margin_m: float = 0.0

    def __post_init__(self) -> None:
        _check(self.width_m > 0, "specimen.width", "> 0", self.width_m)
        _check(self.height_m > 0, "specimen.height", "> 0", self.height_m)
        _check(self.dx_m > 0, "specimen.dx", "> 0", self.dx_m)
        _check(
            self.dx_m <= min(self.width_m, self.height_m) / 4,
            "specimen.dx",
            "<= min(width, height) / 4",
            self.dx_m,
        )
        _check(1.0 <= self.h_over_dx <= 2.0, "numerics.h_over_dx", "[1.0, 2.0]", self.h_over_dx)
        _check(
            self.platen_boundary in ("ghost", "penalty"),
            "model.platen_boundary",
            "'ghost' or 'penalty'",
            self.platen_boundary,
        )
        _check(
            self.ghost_capacity is None or self.ghost_capacity >= 1,
            "model.ghost_capacity",
            "None (from the geometry) or >= 1",
            self.ghost_capacity,
        )
        _check(self.tension in ("paper", "cap"), "model.tension", "'paper' or 'cap'", self.tension)
        _check(
            self.heterogeneity in ("none", "weibull"),
            "material.heterogeneity",
            "'none' or 'weibull'",
            self.heterogeneity,
        )
        _check(
            self.artificial_stress_where in ("tension", "all"),
            "model.artificial_stress_where",
            "'tension' or 'all'",
            self.artificial_stress_where,
        )
        _check(
            0.0 <= self.damage_length_m <= min(self.width_m, self.height_m) / 4,
            "model.damage_length_mm",
            "[0, min(width_mm, height_mm) / 4]",
            self.damage_length_m * 1e3,
        )
        _check(
            self.sharpness is None or self.sharpness > 0,
            "model.sharpness",
            "None (hard) or > 0",
            self.sharpness,
        )
        _check(
            self.dtype in ("float32", "float64"), "numerics.dtype", "float32|float64", self.dtype
        )
        _check(
            self.neighbour_capacity >= 4,
            "numerics.neighbour_capacity",
            ">= 4",
            self.neighbour_capacity,
        )
        _check(self.cell_capacity >= 1, "numerics.cell_capacity", ">= 1", self.cell_capacity)
        _check(0 < self.skin_over_dx <= 2, "numerics.skin_over_dx", "(0, 2]", self.skin_over_dx)
        _check(self.record_every >= 1, "numerics.record_every", ">= 1", self.record_every)

    @property
    def h_m(self) -> float:
        """Smoothing length h (m); kernel support is 2h."""
        return self.h_over_dx * self.dx_m

    @property
    def skin_m(self) -> float:
        return self.skin_over_dx * self.dx_m

    @property
    def cutoff_m(self) -> float:
        """Neighbour list radius: kernel support 2h plus the skin (m)."""
        return 2.0 * self.h_m + self.skin_m

    @property
    def jnp_dtype(self):
        return jnp.float64 if self.dtype == "float64" else jnp.float32

    @property
    def standoff_m(self) -> float:
        """Contact stand-off d0 = dx/2 between a particle centre and a platen plane (m)."""
        return 0.5 * self.dx_m

    def replace(self, **changes) -> Model:
        return dataclasses.replace(self, **changes)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Params:
    """Differentiable scalars, SI units. Build with `Params.create(...)` (validates ranges)."""

    density_kg_m3: jax.Array
    bulk_modulus_pa: jax.Array
    shear_modulus_pa: jax.Array
    cohesion_pa: jax.Array
    residual_cohesion_pa: jax.Array
    friction_angle_rad: jax.Array
    dilatancy_angle_rad: jax.Array
    softening_threshold: jax.Array
    weibull_log10_k: jax.Array  # log10 of k in m^-3
    weibull_m: jax.Array
    platen_speed_m_s: jax.Array
    platen_friction: jax.Array
    ramp_time_s: jax.Array
    dt_s: jax.Array
    av_alpha: jax.Array
    av_beta: jax.Array
    artificial_stress_eps: jax.Array
    xsph_eps: jax.Array
    contact_chi: jax.Array

    @staticmethod
    def create(dtype=jnp.float32, **values: float) -> Params:
        """Validated constructor; every field must be given (`rocksph_jax.case.config.build`
        fills them from a case)."""
        names = [f.name for f in dataclasses.fields(Params)]
        missing = sorted(set(names) - set(values))
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ValueError(f"unknown Params field(s) {unknown}; allowed: {names}")
        if missing:
            raise ValueError(f"missing Params field(s) {missing}")
        v = values
        _check(v["density_kg_m3"] > 0, "material.density_kg_m3", "> 0", v["density_kg_m3"])
        _check(v["bulk_modulus_pa"] > 0, "material.bulk_modulus", "> 0", v["bulk_modulus_pa"])
        _check(v["shear_modulus_pa"] > 0, "material.shear_modulus", "> 0", v["shear_modulus_pa"])
        from rocksph_jax.sph.materials.elastic import poisson_ratio  # elastic imports state

        nu = poisson_ratio(v["bulk_modulus_pa"], v["shear_modulus_pa"])
        _check(-1.0 < nu < 0.5, "material (bulk, shear) moduli", "Poisson ratio in (-1, 0.5)", nu)
        _check(v["cohesion_pa"] > 0, "material.cohesion", "> 0", v["cohesion_pa"])
        _check(
            0 <= v["residual_cohesion_pa"] <= v["cohesion_pa"],
            "material.residual_cohesion",
            "[0, cohesion]",
            v["residual_cohesion_pa"],
        )
        _check(
            0 <= v["friction_angle_rad"] < math.pi / 2,
            "material.friction_angle",
            "[0, 90) deg",
            v["friction_angle_rad"],
        )
        _check(
            0 <= v["dilatancy_angle_rad"] <= v["friction_angle_rad"],
            "material.dilatancy_angle",
            "[0, friction_angle]",
            v["dilatancy_angle_rad"],
        )
        _check(
            v["softening_threshold"] > 0,
            "material.softening_threshold",
            "> 0",
            v["softening_threshold"],
        )
        _check(v["weibull_m"] > 0, "material.weibull_m", "> 0", v["weibull_m"])
        _check(
            v["platen_speed_m_s"] >= 0, "loading.platen_speed_m_s", ">= 0", v["platen_speed_m_s"]
        )
        _check(
            0 <= v["platen_friction"] <= 2,
            "loading.platen_friction",
            "[0, 2]",
            v["platen_friction"],
        )
        _check(v["ramp_time_s"] >= 0, "loading.ramp_time_s", ">= 0", v["ramp_time_s"])
        _check(v["dt_s"] > 0, "numerics.dt", "> 0", v["dt_s"])
        _check(0 <= v["contact_chi"] < 1, "numerics.contact_chi", "[0, 1)", v["contact_chi"])
        _check(0 <= v["xsph_eps"] <= 1, "numerics.xsph_eps", "[0, 1]", v["xsph_eps"])
        return Params(**{k: jnp.asarray(v[k], dtype=dtype) for k in names})

    def replace(self, **changes) -> Params:
        return dataclasses.replace(self, **changes)

    def astype(self, dtype) -> Params:
        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)

    # Derived elastic constants (traced, differentiable).
    @property
    def youngs_modulus_pa(self) -> jax.Array:
        K, G = self.bulk_modulus_pa, self.shear_modulus_pa
        return 9 * K * G / (3 * K + G)

    @property
    def p_wave_speed_m_s(self) -> jax.Array:
        """Longitudinal wave speed c_l = sqrt((K + 4G/3) / rho) (m/s)."""
        return jnp.sqrt((self.bulk_modulus_pa + 4 * self.shear_modulus_pa / 3) / self.density_kg_m3)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class State:
    """Scan carry. N particles; vectors (N, 2), stress (N, 4) = (xx, yy, xy, zz), tension +.

    Positions are `X0 + u` (reference + displacement) so float32 keeps the digits of a step's
    motion. `mass_kg_m` is per unit thickness (2D). `edge_weight` is (N, 2): membership weights
    of the left and right lateral edges used for the lateral strain. Failure bookkeeping:
    `fail_mode` 0 intact, 1 tensile first, 2 shear first. `flaw_log_draw` (N,) is ln E of each
    particle's unit-exponential flaw draw (fixed for the run's seed; used only by
    `Model.heterogeneity = "weibull"`, sph/materials/flaws.py).
    """

    X0: jax.Array  # (N, 2) reference positions, m
    u: jax.Array  # (N, 2) displacement, m
    v: jax.Array  # (N, 2) velocity, m/s
    acc: jax.Array  # (N, 2) acceleration at the current positions, m/s^2
    xsph_dv: jax.Array  # (N, 2) XSPH velocity correction for the next drift, m/s
    rho: jax.Array  # (N,) density, kg/m^3
    sigma: jax.Array  # (N, 4) matrix (undamaged) Cauchy stress, Pa
    eps_p: jax.Array  # (N,) accumulated plastic strain
    damage_cbrt: jax.Array  # (N,) D^(1/3)
    fail_mode: jax.Array  # (N,) int32
    flaw_log_draw: jax.Array  # (N,) ln of the particle's unit-exponential flaw draw
    mass_kg_m: jax.Array  # (N,) kg per m thickness
    edge_weight: jax.Array  # (N, 2) left/right edge weights
    nbrs: NeighbourList
    step: jax.Array  # scalar int32; time = step * Params.dt_s
    work_j_m: jax.Array  # scalar, external work done by the platens (J per m thickness)

    @property
    def n(self) -> int:
        return self.X0.shape[0]

    @property
    def positions(self) -> jax.Array:
        return self.X0 + self.u

    @property
    def damage(self) -> jax.Array:
        return jnp.clip(self.damage_cbrt, 0.0, 1.0) ** 3

    def replace(self, **changes) -> State:
        return dataclasses.replace(self, **changes)
