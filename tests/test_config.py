"""Case files: defaults, validation with TOML key names, --set overrides, round trip, build."""

import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

from rocksph_jax.case.config import (
    DEFAULT_CASE_PATH,
    auto_neighbour_capacity,
    build,
    case_to_toml,
    load_case,
    resolve_case,
)
from rocksph_jax.case.scenes import double_flaw, make_particles
from rocksph_jax.case.schema import DEFAULT_FLAWS, DEFAULTS, markdown_tables
from rocksph_jax.sph.loading import time_to_displacement

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))


def write(tmp_path: Path, text: str, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def raises(field: str, *also: str):
    """pytest.raises(ValueError) whose message names `field` and every string in `also`."""
    pattern = re.escape(field) + "".join(f"(?=[\\s\\S]*{re.escape(a)})" for a in also)
    return pytest.raises(ValueError, match=pattern)


# ---- defaults ---------------------------------------------------------------------------------


def test_default_case_file_is_the_defaults_table():
    case = load_case(None)
    assert DEFAULT_CASE_PATH.is_file()
    for section, keys in DEFAULTS.items():
        if section in ("flaws", "meta"):
            continue
        assert case[section] == {k: spec.default for k, spec in keys.items()}, section
    assert case["flaws"] == DEFAULT_FLAWS
    assert case["meta"]["name"] == "default"


def test_case_file_without_flaws_is_intact_and_named_after_the_file(tmp_path):
    case = load_case(write(tmp_path, "[specimen]\nwidth_mm = 40\n", "my_run.toml"))
    assert case["flaws"] == []
    assert case["specimen"]["width_mm"] == 40.0 and isinstance(case["specimen"]["width_mm"], float)
    assert case["meta"]["name"] == "my_run"
    assert case["material"] == load_case(None)["material"]


def test_flaw_entry_keys_default_and_centre_is_the_specimen_centre(tmp_path):
    text = "[specimen]\nwidth_mm = 40\nheight_mm = 80\n[[flaws]]\nangle_deg = 30\n"
    (flaw,) = load_case(write(tmp_path, text))["flaws"]
    assert flaw == {"length_mm": 14.0, "width_mm": 2.0, "angle_deg": 30.0,
                    "centre_mm": [20.0, 40.0]}


def test_docs_defaults_page_is_up_to_date():
    assert markdown_tables() in (ROOT / "docs" / "defaults.md").read_text()


# ---- validation -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text, field, also",
    [
        ("[material]\ncohesion = 20\n", "material.cohesion", ("cohesion_MPa", "allowed keys")),
        ("[materials]\ncohesion_MPa = 20\n", "'materials'", ("allowed sections",)),
        ("[[flaws]]\nangle = 30\n", "flaws[0].angle", ("angle_deg",)),
        ("[model]\ndamage = 1\n", "model.damage", ("boolean",)),
        ("[material]\ncohesion_MPa = true\n", "material.cohesion_MPa", ("a number",)),
        ("[material]\ncohesion_MPa = '15'\n", "material.cohesion_MPa", ("a number",)),
        ("[numerics]\nrecord_every = 2.5\n", "numerics.record_every", ("an integer",)),
        ("[[flaws]]\ncentre_mm = [25]\n", "flaws[0].centre_mm", ("two numbers",)),
        ("material = 3\n", "material", ("a table",)),
        ("flaws = 3\n", "flaws", ("array of tables",)),
        ("[specimen]\nwidth_mm = -50\n", "specimen.width_mm", ("allowed (0, inf)",)),
        ("[specimen]\ndx_mm = 30\n", "specimen.dx_mm", ("min(width_mm, height_mm) / 4",)),
        ("[material]\nresidual_cohesion_MPa = 20\n", "material.residual_cohesion_MPa",
         ("cohesion_MPa = 15.0",)),
        ("[material]\nshear_modulus_GPa = -1\n", "material.shear_modulus_GPa", ("allowed",)),
        ("[material]\nbulk_modulus_GPa = 0\n", "material.bulk_modulus_GPa", ("Poisson",)),
        ("[material]\ndilatancy_angle_deg = 50\n", "material.dilatancy_angle_deg",
         ("friction_angle_deg = 45.0",)),
        ("[material]\nfriction_angle_deg = 90\n", "material.friction_angle_deg", ("[0, 90)",)),
        ("[material]\ndensity_kg_m3 = 2.41\n", "material.density_kg_m3", ("[100, 25000]",)),
        ("[numerics]\ndtype = 'float16'\n", "numerics.dtype", ("'float32', 'float64'",)),
        ("[numerics]\ncfl = 0.6\n", "numerics.cfl", ("CFL violation", "(0, 0.5]")),
        ("[numerics]\ncfl = 0\n", "numerics.cfl", ("(0, 0.5]",)),
        ("[numerics]\nneighbour_capacity = 2\n", "numerics.neighbour_capacity",
         ("0 or [4, inf)",)),
        ("[numerics]\nchunk_steps = 510\n", "numerics.chunk_steps", ("multiple of",)),
        ("[loading]\nfinal_strain = 0.3\n", "loading.final_strain", ("(0, 0.2]",)),
        ("[loading]\nplaten_speed_m_s = 0\n", "loading.platen_speed_m_s", ("(0, inf)",)),
        ("[model]\ntension = 'bui'\n", "model.tension", ("'paper', 'cap'",)),
        ("[model]\nsharpness = -1\n", "model.sharpness", ("[0, inf)",)),
        ("[model]\ndamage_length_mm = -1\n", "model.damage_length_mm", ("[0, inf)",)),
        ("[[flaws]]\nwidth_mm = 20\n", "flaws[0].width_mm", ("length_mm = 14.0",)),
        ("[[flaws]]\nwidth_mm = 0.5\n", "flaws[0].width_mm", ("dx_mm = 1.0",)),
        ("[[flaws]]\ncentre_mm = [3, 50]\n", "flaws[0].centre_mm", ("ligament",)),
        ("[[flaws]]\ncentre_mm = [60, 50]\n", "flaws[0].centre_mm", ("allowed",)),
        ("[[flaws]]\n[[flaws]]\nangle_deg = 135\n", "flaws[1].centre_mm", ("overlap flaws[0]",)),
    ],
)
def test_validation_errors_name_the_toml_key(tmp_path, text, field, also):
    with raises(field, *also):
        load_case(write(tmp_path, text))


def test_invalid_toml_names_the_file(tmp_path):
    path = write(tmp_path, "[specimen\n")
    with raises(str(path), "not valid TOML"):
        load_case(path)
    with raises("cannot be read"):
        load_case(tmp_path / "missing.toml")


# ---- --set overrides --------------------------------------------------------------------------


def test_set_overrides():
    case = load_case(None, ["material.cohesion_MPa=20", "model.damage=false",
                            "model.tension=cap", "numerics.dtype=float64",
                            "flaws.0.angle_deg=30", "meta.name=run 7",
                            "meta.description=2024"])
    assert case["material"]["cohesion_MPa"] == 20.0
    assert case["model"]["damage"] is False and case["model"]["tension"] == "cap"
    assert case["numerics"]["dtype"] == "float64"
    assert case["flaws"][0]["angle_deg"] == 30.0 and case["meta"]["name"] == "run 7"
    assert case["meta"]["description"] == "2024"  # string keys take the text as written
    assert load_case(None, ["flaws=[]"])["flaws"] == []


def test_set_appends_a_flaw_and_replaces_the_list():
    case = load_case(None, ["flaws.0.centre_mm=[25, 30]", "flaws.1.centre_mm=[25, 75]"])
    assert [f["centre_mm"] for f in case["flaws"]] == [[25.0, 30.0], [25.0, 75.0]]
    case = load_case(None, ["flaws=[{angle_deg = 0}, {angle_deg = 90, centre_mm = [25, 80]}]"])
    assert [f["angle_deg"] for f in case["flaws"]] == [0.0, 90.0]


@pytest.mark.parametrize(
    "text, match",
    [
        ("material.cohesion_MPa", "expected section.key=value"),
        ("cohesion_MPa=20", "expected section.key=value"),
        ("materials.cohesion_MPa=20", "unknown section 'materials'"),
        ("flaws.3.angle_deg=30", "flaw index 3 is out of range"),
        ("flaws.x.angle_deg=30", "flaws.N.key=value"),
    ],
)
def test_bad_set_syntax(text, match):
    with pytest.raises(ValueError, match=re.escape(match)):
        load_case(None, [text])


def test_set_values_are_validated_with_their_key():
    with raises("material.cohesion", "allowed keys"):
        load_case(None, ["material.cohesion=20"])
    with raises("model.damage", "boolean"):
        load_case(None, ["model.damage=maybe"])
    with raises("flaws[0].angle_deg", "[-180, 180]"):
        load_case(None, ["flaws.0.angle_deg=270"])


# ---- round trip -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "source", [None, *EXAMPLES], ids=lambda p: "default" if p is None else p.stem
)
def test_case_to_toml_round_trip(tmp_path, source):
    case = load_case(source, ["material.cohesion_MPa=17.25", "numerics.cfl=0.123456789"])
    text = case_to_toml(case)
    assert load_case(write(tmp_path, text, "other_name.toml")) == case
    assert resolve_case(case) == case  # idempotent


# ---- build ------------------------------------------------------------------------------------


def test_build_default_case_numbers():
    setup = build(load_case(None))
    case = setup.case
    K, G, rho = 3.31e9, 2.5e9, 2410.0
    c_l = math.sqrt((K + 4 * G / 3) / rho)
    assert c_l == pytest.approx(1660.3, abs=0.1)
    dt = 0.3 * 1.3e-3 / (c_l + 0.2)
    assert setup.dt_s == pytest.approx(dt, rel=1e-12)
    ramp = 4 * 0.1 / c_l
    t_end = time_to_displacement(0.012 * 0.1, 0.2, ramp)
    assert setup.n_steps % 20 == 0
    assert (setup.n_steps - 20) * dt < t_end <= setup.n_steps * dt
    m, p = setup.model, setup.params
    assert (m.width_m, m.height_m, m.dx_m, m.h_over_dx) == (0.05, 0.1, 1e-3, 1.3)
    assert m.sharpness is None and m.tension == "paper" and m.record_every == 20
    assert m.neighbour_capacity == auto_neighbour_capacity(m) == 24  # 20 lattice neighbours
    assert m.neighbour_capacity % 4 == 0
    assert p.cohesion_pa.dtype == jnp.float32
    assert float(p.cohesion_pa) == 15e6 and float(p.dt_s) == pytest.approx(dt, rel=1e-6)
    assert float(p.friction_angle_rad) == pytest.approx(math.pi / 4)
    assert float(p.ramp_time_s) == pytest.approx(ramp, rel=1e-6)
    assert setup.particles.n == 5000 - 28
    assert setup.chunk_steps == 500 and case == load_case(None)


def test_build_options():
    setup = build(load_case(None, ["model.sharpness=50", "numerics.neighbour_capacity=64",
                                   "numerics.dtype=float64"]))  # conftest enables x64
    assert setup.model.sharpness == 50.0 and setup.model.neighbour_capacity == 64
    assert setup.params.cohesion_pa.dtype == jnp.float64
    setup = build(load_case(None, ["model.damage_length_mm=0.9"]))
    assert setup.model.damage_length_m == pytest.approx(0.9e-3, rel=1e-12)  # mm -> m
    with raises("model.damage_length_mm", "min(width_mm, height_mm) / 4"):
        build(load_case(None, ["model.damage_length_mm=20"]))  # 50 mm wide: at most 12.5


def test_float64_without_x64_is_refused():
    case = load_case(None, ["numerics.dtype=float64"])
    with jax.enable_x64(False), raises("numerics.dtype", "JAX_ENABLE_X64"):
        build(case)


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_every_example_loads_and_builds(path):
    setup = build(load_case(path))
    assert setup.case["meta"]["name"] == path.stem
    assert setup.n_steps > 0 and setup.particles.n > 4900
    n_flaws = len(setup.case["flaws"])
    assert n_flaws == {"intact": 0, "double": 2}.get(path.stem.split("_")[0], 1)


def test_example_set_matches_the_paper():
    names = {p.stem for p in EXAMPLES}
    assert names == {
        "intact_elastic_frictionless",
        *(f"single_flaw_{a:02d}deg" for a in (0, 30, 45, 60, 75)),
        *(f"double_flaw_{k}" for k in "abc"),
        *(f"flaw_length_{n}mm" for n in (10, 14, 20, 26)),
    }


def test_intact_elastic_example():
    setup = build(load_case(ROOT / "examples" / "intact_elastic_frictionless.toml"))
    m = setup.model
    assert not (m.plasticity or m.damage or m.friction)
    assert float(setup.params.platen_friction) == 0.0
    assert setup.case["loading"]["final_strain"] == 0.0025
    assert setup.particles.n == 5000


@pytest.mark.parametrize("arrangement", "abc")
def test_double_flaw_examples_match_scenes(arrangement):
    setup = build(load_case(ROOT / "examples" / f"double_flaw_{arrangement}.toml"))
    expected = double_flaw(arrangement)
    assert [f.to_mm() for f in setup.specimen.flaws] == [f.to_mm() for f in expected.flaws]
    assert setup.particles.n == make_particles(expected).n


def test_platen_boundary_is_a_case_key():
    s = build(load_case(None, ['model.platen_boundary="penalty"', "specimen.dx_mm=2"]))
    assert s.model.platen_boundary == "penalty"
    assert build(load_case(None, ["specimen.dx_mm=2"])).model.platen_boundary == "ghost"
    with pytest.raises(ValueError, match="platen_boundary"):
        load_case(None, ['model.platen_boundary="glue"'])
