"""The Grady-Kipp tensile strength at a strain rate (calibration/tensile.py): the derived
sigma_t = E eps' t* (m+3)/(m+4) against a single plane-strain material point pulled at constant
rate (damage only), its exact inverse (log10 k from sigma_t and m), and the fit transform."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from calibration import tensile, transforms
from rocksph_jax.sph.materials import crack_speed, uniaxial_plane_strain_point
from tests._materials_helpers import model, rock


@pytest.mark.parametrize("axial_rate, m", [(20.0, 9.0), (2.0, 9.0), (20.0, 6.0)])
def test_strength_matches_a_material_point(axial_rate, m):
    """Plane strain, free lateral face: sigma_yy = E eps / (1 - nu^2) and the local tensile
    strain sigma_1 / E grows at axial_rate / (1 - nu^2). The point's peak stress converges to
    the formula at first order in dt (explicit damage update): error halves when dt halves."""
    p = rock(weibull_log10_k=29.0, weibull_m=m, cohesion_pa=1e9, residual_cohesion_pa=1e9)
    K, G = float(p.bulk_modulus_pa), float(p.shear_modulus_pa)
    nu = (3 * K - 2 * G) / (2 * (3 * K + G))
    E = float(p.youngs_modulus_pa)
    rate = axial_rate / (1 - nu**2)
    expect = float(tensile.strength_pa(p.weibull_log10_k, p.weibull_m, E, crack_speed(p), rate))
    t_peak = expect / (E * rate) * (m + 4) / (m + 3)
    errs = []
    for n in (2000, 4000):  # dt = 2.5 t* / n
        out = uniaxial_plane_strain_point(model(plasticity=False), p, axial_rate, n,
                                          2.5 * t_peak / n)
        errs.append(float(np.max(np.asarray(out["axial_stress_pa"]))) / expect - 1.0)
    assert abs(errs[1]) < 1e-3  # 0.03 % at dt = t* / 1600
    assert errs[1] == pytest.approx(errs[0] / 2, rel=0.1)  # first order in dt


def test_strength_rate_scaling_and_exact_inverse():
    p = rock()
    E, cg = p.youngs_modulus_pa, crack_speed(p)
    for m in (4.0, 9.0, 20.0):
        s1 = tensile.strength_pa(jnp.asarray(30.0), jnp.asarray(m), E, cg, 1.0)
        s2 = tensile.strength_pa(jnp.asarray(30.0), jnp.asarray(m), E, cg, 10.0)
        assert float(s2 / s1) == pytest.approx(10 ** (3 / (m + 3)), rel=1e-12)
        lk = tensile.log10_k(s1, jnp.asarray(m), E, cg, 1.0)
        assert float(lk) == pytest.approx(30.0, abs=1e-10)


def test_fit_transform_sets_log10_k_from_strength_and_m():
    mdl, p = model(), rock(weibull_log10_k=29.0, weibull_m=9.0)
    specs = transforms.specs(["tensile_strength_MPa", "weibull_m"])
    sigma_mpa = transforms.params_value(p, specs, mdl)[0]
    # the same strength with another m: log10 k moves so that sigma_t stays
    q = transforms.apply(p, [s.field for s in specs], jnp.asarray([sigma_mpa * 1e6, 12.0]), mdl)
    assert float(q.weibull_m) == 12.0 and float(q.weibull_log10_k) != pytest.approx(29.0)
    assert transforms.params_value(q, specs, mdl)[0] == pytest.approx(sigma_mpa, rel=1e-12)
    back = transforms.apply(q, [s.field for s in specs], jnp.asarray([sigma_mpa * 1e6, 9.0]),
                            mdl)
    assert float(back.weibull_log10_k) == pytest.approx(29.0, abs=1e-10)
    with pytest.raises(ValueError, match="give one of"):
        transforms.specs(["tensile_strength_MPa", "weibull_log10_k"])
