"""Artificial stress only where the tensile instability lives (`model.artificial_stress_where`).

The intact, frictionless Drucker-Prager specimen of tests/test_platen_boundary.py (20 x 40 mm,
dx 2 mm, float64): all of it is in compression before the peak, so with "tension" (the default)
the artificial stress must not move the peak; "all" (Monaghan/Gray on every tensile principal
stress, the code before) adds lateral tension in the bulk and lowers it (docs/platens.md).
"""

import jax
import numpy as np
import pytest

from rocksph_jax.sph import integrate, physics
from tests import _sph

_sim = jax.jit(integrate.simulate, static_argnums=(0, 3))
INTACT_DP = ("flaws=[]", "specimen.width_mm=20", "specimen.height_mm=40", "specimen.dx_mm=2",
             'numerics.dtype="float64"', "model.friction=false", "loading.platen_friction=0",
             "material.weibull_log10_k=22", "loading.final_strain=0.008")


def _peak_mpa(*sets):
    s = _sph.setup(None, *INTACT_DP, *sets)
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    _, rec = _sim(s.model, s.params, st, s.n_steps)
    assert bool(np.all(rec.finite))
    return float(np.max(np.asarray(rec.top_force_n_m))) / s.model.width_m / 1e6


@pytest.fixture(scope="module")
def peaks():
    return {
        "off": _peak_mpa("model.artificial_stress=false"),
        "tension": _peak_mpa("model.artificial_stress=true"),
        "all": _peak_mpa("model.artificial_stress=true", 'model.artificial_stress_where="all"'),
    }


def test_intact_drucker_prager_peak_is_unbiased_by_the_artificial_stress(peaks):
    print(peaks)
    assert abs(peaks["tension"] / peaks["off"] - 1) < 0.02
    # the everywhere form is the biased one being fixed (-19 % in docs/platens.md)
    assert peaks["all"] < 0.95 * peaks["off"]


def test_weight_is_one_in_tension_or_damage_and_zero_in_intact_compression():
    s = _sph.setup(None, *INTACT_DP)
    c0 = float(s.params.cohesion_pa)
    sigma = np.array([
        [0.0, -10.0, 0.0, -2.0],  # uniaxial compression, intact
        [1.0, -10.0, 0.0, -2.0],  # lateral tension, compressive mean, intact
        [1.0, 1.0, 0.0, 0.4],  # tensile mean
        [0.0, -10.0, 0.0, -2.0],  # compression, damaged D = 0.25
        [0.0, -10.0, 0.0, -2.0],  # compression, D = 0.5 (tensile-failed)
    ]) * 1e6
    dcbrt = np.array([0.0, 0.0, 0.0, 0.25 ** (1 / 3), 0.5 ** (1 / 3)])
    w = np.asarray(physics.artificial_stress_weight(s.model, s.params, sigma, dcbrt))
    np.testing.assert_allclose(w, [0.0, 0.0, 1.0, 0.5, 1.0], atol=1e-12)
    assert physics.artificial_stress_weight(
        s.model.replace(artificial_stress_where="all"), s.params, sigma, dcbrt) is None
    assert c0 > 0
