"""Constitutive models: plane-strain hypoelasticity, Drucker-Prager shear plasticity with cohesion
softening, Grady-Kipp tensile damage, their coupling, and single material point drivers.

Stress (..., 4) = (xx, yy, xy, zz) in Pa, tension positive; see docs/materials.md.
"""

from rocksph_jax.sph.materials.drucker_prager import (
    dp_constants,
    plane_strain_ucs,
    return_factors,
    return_map,
    softened_cohesion,
    switch_scale_pa,
    tension_cap,
    xi,
    yield_function,
)
from rocksph_jax.sph.materials.elastic import (
    compose,
    deviator,
    invariants,
    jaumann_rate,
    max_principal,
    plane_strain_modulus,
    poisson_ratio,
    principal_in_plane,
    safe_sqrt,
    sqrt_j2,
    youngs_modulus,
)
from rocksph_jax.sph.materials.grady_kipp import (
    EPS_SCALE,
    crack_speed,
    damage_cbrt_rate,
    failure_time,
    gk_alpha,
    gk_log_alpha,
    local_tensile_strain,
)
from rocksph_jax.sph.materials.mixed import (
    constitutive_update,
    damage_diagnostic,
    mean_weight,
    weaken,
)
from rocksph_jax.sph.materials.point import material_point, uniaxial_plane_strain_point

__all__ = [
    "EPS_SCALE",
    "compose",
    "constitutive_update",
    "crack_speed",
    "damage_cbrt_rate",
    "damage_diagnostic",
    "deviator",
    "dp_constants",
    "failure_time",
    "gk_alpha",
    "gk_log_alpha",
    "invariants",
    "jaumann_rate",
    "local_tensile_strain",
    "material_point",
    "max_principal",
    "mean_weight",
    "plane_strain_modulus",
    "plane_strain_ucs",
    "poisson_ratio",
    "principal_in_plane",
    "return_factors",
    "return_map",
    "safe_sqrt",
    "softened_cohesion",
    "sqrt_j2",
    "switch_scale_pa",
    "tension_cap",
    "uniaxial_plane_strain_point",
    "weaken",
    "xi",
    "yield_function",
    "youngs_modulus",
]
