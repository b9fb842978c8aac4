"""The one table of case keys (rocksph_jax.case.schema) is what every layer reads: `Params` and
`Model` fields, SI factors and units, the calibration's fit parameters, and the defaults."""

from __future__ import annotations

import dataclasses
import math

import pytest

from calibration import transforms
from rocksph_jax import io
from rocksph_jax.case import config, schema
from rocksph_jax.sph.materials.elastic import poisson_ratio
from rocksph_jax.sph.state import Model, Params

SI_UNIT = {"MPa": ("Pa", 1e6), "GPa": ("Pa", 1e9), "deg": ("rad", math.pi / 180.0),
           "kg/m^3": ("kg/m^3", 1.0), "m/s": ("m/s", 1.0), "1": ("1", 1.0),
           "log10(m^-3)": ("log10(m^-3)", 1.0)}
DERIVED = {"ramp_time_s", "dt_s"}  # computed by config.build from several keys


def test_every_params_field_has_one_case_key_with_its_si_unit():
    fields = {f.name for f in dataclasses.fields(Params)}
    keys = schema.param_keys()
    assert set(keys) == fields - DERIVED
    for field, (sec, key, spec) in keys.items():
        unit, factor = SI_UNIT[spec.unit]
        assert spec.si == factor, f"{sec}.{key}"
        assert io.param_unit(field) == unit, f"{sec}.{key} -> {field}"


def test_build_puts_each_key_into_its_field(monkeypatch):
    case = config.load_case(None, ["material.cohesion_MPa=12.5", "loading.platen_friction=0.4",
                                   "material.friction_angle_deg=40"])
    p = config.build(case).params
    assert float(p.cohesion_pa) == pytest.approx(12.5e6, rel=1e-7)
    assert float(p.platen_friction) == pytest.approx(0.4, rel=1e-7)
    assert float(p.friction_angle_rad) == pytest.approx(math.radians(40.0), rel=1e-7)


def test_model_defaults_are_the_case_defaults():
    defaults = {f.name: f.default for f in dataclasses.fields(Model)}
    for field, (sec, key, spec) in schema.model_keys().items():
        assert defaults[field] == spec.default, f"Model.{field} vs {sec}.{key}"
    assert defaults["sharpness"] is None and schema.key("model.sharpness").default == 0.0


def test_fit_parameters_take_field_unit_and_bounds_from_the_schema():
    for path in transforms.FIT_KEYS:
        k, p = schema.key(path), transforms.PARAMETERS[path.split(".")[1]]
        assert (p.field, p.unit, p.si_factor, p.lo, p.hi) == (k.param, k.unit, k.si, k.lo, k.hi)


def test_one_poisson_ratio():
    """One formula: the case check and the material law use the same function."""
    assert poisson_ratio(3.31e9, 2.5e9) == pytest.approx(0.198, abs=5e-4)  # Table 1: nu 0.198
    assert config.poisson_ratio is poisson_ratio
