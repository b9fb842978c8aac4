"""Case files (TOML) -> a resolved case dict -> `Setup` (Model, Params, particles, step count).

A case file has the sections `[meta]`, `[specimen]`, `[[flaws]]`, `[material]`, `[loading]`,
`[model]`, `[numerics]` with the keys of `defaults.DEFAULTS` (units in the key names: mm, MPa,
GPa, degrees, strain as a fraction). Every key is optional and takes its default; unknown sections
or keys, wrong types and out-of-range values are refused with a ValueError that names the key as
written in the file (`material.cohesion_MPa`, `flaws[1].angle_deg`) and what is allowed.

Flaws: a case file without `[[flaws]]` (or with `flaws = []`) is an INTACT specimen. The built-in
default case (`load_case(None)`, the file `cases/default.toml`) has one 14 x 2 mm flaw at 45 deg at
the centre. A key left out of a `[[flaws]]` entry takes its default (length 14 mm, width 2 mm,
angle 45 deg, centre = the specimen centre).

Overrides (`--set` on the command line, `sets` here) are `path=value` with the value parsed as a
TOML value (a bare word that is not TOML, or any value of a string key, is taken as a string):
`material.cohesion_MPa=20`, `model.damage=false`, `model.tension=cap`, `flaws=[]`,
`flaws.0.angle_deg=30`; `flaws.N.key=...` with N equal to the number of flaws appends a new
(default) flaw first.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import tomli_w

from rocksph_jax.case.scenes import Flaw, Particles, Specimen, make_particles
from rocksph_jax.case.schema import DEFAULTS, SECTIONS, Key, model_keys, param_keys
from rocksph_jax.sph.loading import time_to_displacement
from rocksph_jax.sph.materials.elastic import poisson_ratio
from rocksph_jax.sph.state import Model, Params

__all__ = [
    "DEFAULT_CASE_PATH",
    "Setup",
    "load_case",
    "resolve_case",
    "case_to_toml",
    "specimen_from_case",
    "auto_neighbour_capacity",
    "time_step",
    "build",
    "MAX_PARTICLES",
    "MAX_PLATEN_STEP_OVER_DX",
]

DEFAULT_CASE_PATH = Path(__file__).parents[1] / "cases" / "default.toml"
_MM, _MPA, _GPA = 1e-3, 1e6, 1e9
MAX_PARTICLES = 5_000_000  # lattice particles a case may ask for (a unit slip in dx_mm)
MAX_PLATEN_STEP_OVER_DX = 0.1  # platen travel per time step, in dx (a CFL bound on the load)


# ---- reading and overriding -------------------------------------------------------------------


def load_case(path: str | Path | None, sets: Sequence[str] = ()) -> dict[str, Any]:
    """Read a case file (None: the built-in default case), apply `sets` overrides in order, and
    return the resolved case: every section and key present, types normalised, ranges checked."""
    src = DEFAULT_CASE_PATH if path is None else Path(path)
    if src.is_dir():
        raise ValueError(f"case file {str(src)!r} is a directory: allowed a TOML case file "
                         "(e.g. examples/single_flaw_45deg.toml)")
    try:
        with open(src, "rb") as f:
            data = f.read()
    except FileNotFoundError:
        raise ValueError(f"case file {str(src)!r} cannot be read: no such file") from None
    except OSError as err:
        raise ValueError(f"case file {str(src)!r} cannot be read: "
                         f"{err.strerror or err}") from None
    try:
        raw = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise ValueError(f"case file {str(src)!r} is not a TOML text file (not UTF-8 at byte "
                         f"{err.start}): allowed a UTF-8 TOML case file") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"case file {str(src)!r} is not valid TOML: {err}") from None
    for text in sets:
        _apply_set(raw, text)
    return resolve_case(raw, name=None if path is None else src.stem)


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word, e.g. model.tension=cap


def _apply_set(raw: dict[str, Any], text: str) -> None:
    """Apply one `path=value` override to the raw (unresolved) case in place."""
    lhs, sep, rhs = text.partition("=")
    parts = lhs.strip().split(".")
    if not sep or not all(parts):
        raise ValueError(f"--set {text!r}: expected section.key=value, flaws=[...] or "
                         "flaws.N.key=value")
    value = _parse_value(rhs.strip())
    if parts[0] == "flaws":
        if len(parts) == 1:
            raw["flaws"] = value
            return
        flaws = raw.setdefault("flaws", [])
        if len(parts) != 3 or not parts[1].isdigit() or not isinstance(flaws, list):
            raise ValueError(f"--set {text!r}: expected flaws=[...] or flaws.N.key=value")
        i = int(parts[1])
        if i > len(flaws):
            raise ValueError(f"--set {text!r}: flaw index {i} is out of range: allowed "
                             f"0..{len(flaws)} ({len(flaws)} appends a flaw)")
        if i == len(flaws):
            flaws.append({})
        if not isinstance(flaws[i], dict):
            raise ValueError(f"--set {text!r}: flaws[{i}] is not a table")
        flaws[i][parts[2]] = value
        return
    if len(parts) != 2:
        raise ValueError(f"--set {text!r}: expected section.key=value")
    section, key = parts
    if section not in SECTIONS:
        raise ValueError(f"--set {text!r}: unknown section {section!r}; allowed: "
                         + ", ".join(SECTIONS))
    table = raw.setdefault(section, {})
    if not isinstance(table, dict):
        raise ValueError(f"--set {text!r}: [{section}] is not a table")
    spec = DEFAULTS[section].get(key)
    if spec is not None and isinstance(spec.default, str) and not isinstance(value, str):
        value = rhs.strip()  # a string key: meta.name=2024 is the name "2024"
    table[key] = value


# ---- resolving: types, ranges, defaults -------------------------------------------------------


def _check_value(field: str, value: Any, spec: Key) -> Any:
    """Type-check and range-check one value; ints become floats for number keys."""
    kind = type(spec.default)
    is_num = isinstance(value, int | float) and not isinstance(value, bool)
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        ok = is_num
        value = float(value) if ok else value
    elif kind is str:
        ok = isinstance(value, str)
    else:  # list of two numbers
        ok = isinstance(value, list) and len(value) == 2 and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        )
        value = [float(v) for v in value] if ok else value
    if not ok:
        raise ValueError(f"{field} = {value!r} has the wrong type: expected {spec.kind}, got "
                         f"{type(value).__name__}")
    if not spec.in_range(value):
        cfl = " (CFL violation: the time step would outrun the wave speed)" if (
            field == "numerics.cfl" and value > 0.5) else ""
        raise ValueError(f"{field} = {value!r} is out of range{cfl}: allowed "
                         f"{spec.allowed()}{_unit_hint(value, spec)}")
    return value


def _unit_hint(value: Any, spec: Key) -> str:
    """' (the unit is MPa: ...)' when a too-large value looks like one given in Pa."""
    scale = {"MPa": 1e6, "GPa": 1e9}.get(spec.unit)
    if scale is None or not isinstance(value, float) or spec.hi is None or not (
            math.isfinite(value) and value > spec.hi):
        return ""
    return (f" (the unit is {spec.unit}: {value:g} Pa would be {value / scale:g} {spec.unit})")


def _resolve_table(label: str, table: Any, keys: Mapping[str, Key],
                   defaults: Mapping[str, Any] | None = None) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ValueError(f"{label} = {table!r} has the wrong type: expected a table")
    unknown = [k for k in table if k not in keys]
    if unknown:
        raise ValueError(f"unknown key {label}.{unknown[0]}; allowed keys: " + ", ".join(keys))
    out = {}
    for key, spec in keys.items():
        default = spec.default if defaults is None else defaults[key]
        out[key] = _check_value(f"{label}.{key}", table.get(key, copy.deepcopy(default)), spec)
    return out


def resolve_case(raw: Mapping[str, Any], *, name: str | None = None) -> dict[str, Any]:
    """Fill in defaults and validate a raw case (as parsed from TOML); returns a new dict.

    Idempotent: a resolved case resolves to itself. `name` is the default of `meta.name`.
    """
    unknown = [k for k in raw if k not in SECTIONS]
    if unknown:
        raise ValueError(f"unknown section {unknown[0]!r}; allowed sections: "
                         + ", ".join(SECTIONS))
    case: dict[str, Any] = {}
    for section in SECTIONS:
        if section == "flaws":
            case["flaws"] = _resolve_flaws(raw.get("flaws", []), case["specimen"])
            continue
        case[section] = _resolve_table(section, raw.get(section, {}), DEFAULTS[section])
    if name is not None and "name" not in raw.get("meta", {}):
        case["meta"]["name"] = name
    _cross_checks(case)
    specimen_from_case(case)  # geometry checks: dx, flaw width, ligaments, overlaps
    return case


def _resolve_flaws(flaws: Any, specimen: Mapping[str, float]) -> list[dict[str, Any]]:
    if not isinstance(flaws, list):
        raise ValueError(f"flaws = {flaws!r} has the wrong type: expected an array of tables "
                         "([[flaws]] entries, or flaws = [] for an intact specimen)")
    defaults = {k: s.default for k, s in DEFAULTS["flaws"].items()}
    defaults["centre_mm"] = [specimen["width_mm"] / 2, specimen["height_mm"] / 2]
    out = [_resolve_table(f"flaws[{i}]", f, DEFAULTS["flaws"], defaults)
           for i, f in enumerate(flaws)]
    for i, f in enumerate(out):
        if f["width_mm"] > f["length_mm"]:
            raise ValueError(f"flaws[{i}].width_mm = {f['width_mm']!r} is out of range: allowed "
                             f"(0, length_mm = {f['length_mm']!r}]")
    return out


def _cross_checks(case: Mapping[str, Any]) -> None:
    """Ranges involving two keys, named by their TOML keys."""
    m = case["material"]
    if m["residual_cohesion_MPa"] > m["cohesion_MPa"]:
        raise ValueError(f"material.residual_cohesion_MPa = {m['residual_cohesion_MPa']!r} is out "
                         f"of range: allowed [0, cohesion_MPa = {m['cohesion_MPa']!r}]")
    K, G = m["bulk_modulus_GPa"], m["shear_modulus_GPa"]
    nu = poisson_ratio(K, G)
    if not -1.0 < nu < 0.5:  # implied by K, G > 0; kept as a guard if those ranges change
        raise ValueError(f"material.bulk_modulus_GPa = {K!r} with material.shear_modulus_GPa = "
                         f"{G!r} gives Poisson ratio {nu:.4g}: allowed (-1, 0.5)")
    if m["dilatancy_angle_deg"] > m["friction_angle_deg"]:
        raise ValueError(f"material.dilatancy_angle_deg = {m['dilatancy_angle_deg']!r} is out of "
                         f"range: allowed [0, friction_angle_deg = {m['friction_angle_deg']!r}]")
    n = case["numerics"]
    if n["chunk_steps"] % n["record_every"]:
        raise ValueError(f"numerics.chunk_steps = {n['chunk_steps']!r} is out of range: allowed a "
                         f"multiple of numerics.record_every = {n['record_every']!r}")
    name = case["meta"]["name"]
    if not name.strip() or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise ValueError(f"meta.name = {name!r} is out of range: allowed a non-empty name "
                         "without '/', '\\' (it names the default output folder runs/<name>)")
    s = case["specimen"]
    n_lattice = (s["width_mm"] / s["dx_mm"]) * (s["height_mm"] / s["dx_mm"])
    if n_lattice > MAX_PARTICLES:
        dx_min = math.sqrt(s["width_mm"] * s["height_mm"] / MAX_PARTICLES)
        raise ValueError(f"specimen.dx_mm = {s['dx_mm']!r} is out of range: it gives "
                         f"{n_lattice:.3g} particles; allowed dx_mm >= {dx_min:.3g} (at most "
                         f"{MAX_PARTICLES:,} particles; is dx in mm?)")
    speed = case["loading"]["platen_speed_m_s"]
    dt, c_l = time_step(case)
    ratio = speed * dt / (s["dx_mm"] * _MM)
    if ratio > MAX_PLATEN_STEP_OVER_DX:
        v_max = MAX_PLATEN_STEP_OVER_DX * c_l / (n["cfl"] * n["h_over_dx"]
                                                 - MAX_PLATEN_STEP_OVER_DX)
        raise ValueError(f"loading.platen_speed_m_s = {speed!r} is out of range (CFL: the "
                         f"platen moves {ratio:.3g} dx per time step): allowed (0, {v_max:.4g}] "
                         f"m/s, at most {MAX_PLATEN_STEP_OVER_DX:g} dx per step with "
                         f"numerics.cfl = {n['cfl']!r}")


def time_step(case: Mapping[str, Any]) -> tuple[float, float]:
    """(dt, c_l) of a resolved case: dt = cfl h / (c_l + platen speed) (s), h = h_over_dx dx,
    c_l = sqrt((K + 4G/3) / rho) (m/s)."""
    mat, num = case["material"], case["numerics"]
    K, G = mat["bulk_modulus_GPa"] * _GPA, mat["shear_modulus_GPa"] * _GPA
    c_l = math.sqrt((K + 4.0 * G / 3.0) / mat["density_kg_m3"])
    dx = case["specimen"]["dx_mm"] * _MM
    return num["cfl"] * num["h_over_dx"] * dx / (c_l + case["loading"]["platen_speed_m_s"]), c_l


def case_to_toml(case: Mapping[str, Any]) -> str:
    """The resolved case as TOML text; `load_case` of it gives the same dict back exactly."""
    resolved = resolve_case(case)
    header = (
        f"# rocksph_jax case {resolved['meta']['name']!r}, resolved (every key written).\n"
        "# Units in the key names: mm, MPa, GPa, deg, kg_m3, m_s; strains are fractions.\n"
    )
    return header + tomli_w.dumps(resolved)


# ---- building the simulation objects ----------------------------------------------------------


def specimen_from_case(case: Mapping[str, Any]) -> Specimen:
    """The validated `Specimen` (SI) of a resolved case."""
    s = case["specimen"]
    flaws = [Flaw.from_mm(f["length_mm"], f["width_mm"], f["angle_deg"], f["centre_mm"])
             for f in case["flaws"]]
    return Specimen.from_mm(s["width_mm"], s["height_mm"], s["dx_mm"], flaws)


# Headroom of the automatic neighbour capacity over the square lattice's count: compression and
# crushing crowd particles a little; more than that is caught by the overflow flag and the
# chunk loop's retry with a grown capacity (run.chunks.grow_capacity), never dropped. The pair
# passes cost in proportion to K, so the headroom is a speed setting (docs/performance.md).
NEIGHBOUR_HEADROOM = 1.2


def auto_neighbour_capacity(model: Model) -> int:
    """1.2 x the square lattice's neighbour count within the list radius (2h + skin), rounded
    up to a multiple of 4 (24 at the default h = 1.3 dx, skin 0.1 dx: 20 lattice neighbours)."""
    r = model.cutoff_m / model.dx_m
    n = math.floor(r)
    count = sum(1 for i in range(-n, n + 1) for j in range(-n, n + 1) if 0 < i * i + j * j <= r * r)
    return 4 * math.ceil(NEIGHBOUR_HEADROOM * count / 4)


@dataclasses.dataclass(frozen=True, eq=False)
class Setup:
    """Everything a run needs, built from a resolved case (SI units inside).

    `n_steps` steps of `dt_s` (s) bring the top platen to `final_strain * height`, ramp included;
    it is rounded up to a multiple of `numerics.record_every` (whole records), so a run ends at
    final_strain or at most record_every - 1 steps past it.
    """

    model: Model
    params: Params
    particles: Particles
    specimen: Specimen
    n_steps: int
    dt_s: float
    case: dict[str, Any]

    @property
    def seed(self) -> int:
        """Seed of the particles' flaw draws (material.seed); `initial_state(..., seed=)`."""
        return int(self.case["material"]["seed"])

    @property
    def chunk_steps(self) -> int:
        """Steps per host chunk of the driver (numerics.chunk_steps)."""
        return int(self.case["numerics"]["chunk_steps"])


def build(case: Mapping[str, Any]) -> Setup:
    """Build Model, Params, particles and the step count of a case (resolved here if not yet).

    dt = cfl h / (c_l + platen_speed), h = h_over_dx dx, c_l = sqrt((K + 4G/3) / rho);
    ramp time = ramp_transit_times * height / c_l.
    """
    case = resolve_case(case)
    load = case["loading"]
    mod, num = case["model"], case["numerics"]
    if num["dtype"] == "float64" and not jax.config.jax_enable_x64:
        raise ValueError("numerics.dtype = 'float64' needs 64-bit JAX: set JAX_ENABLE_X64=1 or "
                         "jax.config.update('jax_enable_x64', True) before building; allowed "
                         "without it: 'float32'")
    specimen = specimen_from_case(case)
    speed = load["platen_speed_m_s"]
    dx = specimen.dx_m
    dt, c_l = time_step(case)
    ramp = load["ramp_transit_times"] * specimen.height_m / c_l
    t_end = time_to_displacement(load["final_strain"] * specimen.height_m, speed, ramp)
    every = num["record_every"]  # whole records: simulate() needs a multiple of record_every
    n_steps = every * max(1, math.ceil(t_end / dt / every * (1 - 1e-12)))

    capacity = num["neighbour_capacity"]
    model = Model(
        width_m=specimen.width_m,
        height_m=specimen.height_m,
        dx_m=dx,
        **{field: case[sec][key] for field, (sec, key, _) in model_keys().items()},
        sharpness=None if mod["sharpness"] == 0 else mod["sharpness"],
        damage_length_m=mod["damage_length_mm"] * 1e-3,
        neighbour_capacity=max(capacity, 4),
    )
    if capacity == 0:
        model = model.replace(neighbour_capacity=auto_neighbour_capacity(model))
    params = Params.create(
        dtype=model.jnp_dtype,
        **{field: case[sec][key] * spec.si for field, (sec, key, spec) in param_keys().items()},
        ramp_time_s=ramp,
        dt_s=dt,
    )
    return Setup(model=model, params=params, particles=make_particles(specimen),
                 specimen=specimen, n_steps=n_steps, dt_s=dt, case=case)
