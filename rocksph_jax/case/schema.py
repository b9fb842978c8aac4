"""The one table of case keys: value, unit, allowed range, why, and where it goes in SI.

`DEFAULTS[section][key]` is a `Key`. The table is what `config.load_case` fills in, what it checks
types and ranges against, what `config.build` converts to `Params` (`Key.param`, `Key.si`) and
`Model` (`Key.model`) fields, what the calibration's fit parameters take their field, unit,
factor and bounds from (`calibration.transforms`), and what `docs/defaults.md` shows
(`markdown_tables()` writes the tables of that page). Units are the user's (mm, MPa, GPa,
degrees, strain as a fraction); the library converts to SI. `DEFAULT_FLAWS` is the flaw of
the built-in default case (`cases/default.toml`); a case file without `[[flaws]]` is an intact
specimen.

Ranges that involve two keys (residual cohesion <= cohesion, dilatancy <= friction angle, the
Poisson ratio implied by the moduli, dx <= min(width, height) / 4, flaws inside the specimen) are
checked in `config` and `scenes` and are written in the `allowed` text here.
"""

from __future__ import annotations

import copy
import dataclasses
import math

__all__ = ["Key", "DEFAULTS", "DEFAULT_FLAWS", "SECTIONS", "markdown_tables", "key", "param_keys",
           "model_keys"]

Value = bool | int | float | str | list[float]


@dataclasses.dataclass(frozen=True)
class Key:
    """One case-file key: its default, unit, allowed range and a one-line justification.

    The expected type is the type of `default` (int keys take integers only, float keys take
    integers or floats, bool keys take true/false only, list keys take [x, y] numbers).
    `lo`/`hi` bound numbers (`lo_open`/`hi_open` exclude the bound); `also` lists values allowed
    outside the bounds (e.g. 0 = automatic); `choices` lists the allowed strings.
    """

    default: Value
    unit: str
    why: str
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    also: tuple[float, ...] = ()
    choices: tuple[str, ...] = ()
    note: str = ""  # extra text for the allowed range (a constraint involving another key)
    param: str = ""  # the Params field this key sets (SI value = value * si), if any
    si: float = 1.0  # factor user unit -> SI (MPa -> Pa: 1e6; deg -> rad: pi / 180)
    model: str = ""  # the Model field this key sets, if any (same value)

    @property
    def kind(self) -> str:
        """Expected TOML type in words."""
        return {
            bool: "a boolean (true/false)",
            int: "an integer",
            float: "a number",
            str: "a string",
            list: "an array of two numbers [x, y]",
        }[type(self.default)]

    def allowed(self) -> str:
        """Allowed range in words, e.g. '(0, 0.5]' or 'one of 'paper', 'cap''."""
        if self.choices:
            text = "one of " + ", ".join(repr(c) for c in self.choices)
        elif isinstance(self.default, bool):
            text = "true or false"
        elif isinstance(self.default, str):
            text = "any string"
        elif self.lo is None and self.hi is None:
            text = "any finite values"
        else:
            lo = "-inf" if self.lo is None else _num(self.lo)
            hi = "inf" if self.hi is None else _num(self.hi)
            left = "(" if self.lo_open or self.lo is None else "["
            right = ")" if self.hi_open or self.hi is None else "]"
            text = f"{left}{lo}, {hi}{right}"
            if self.also:
                text = " or ".join([*(_num(a) for a in self.also), text])
        return f"{text}{'; ' + self.note if self.note else ''}"

    def in_range(self, value: Value) -> bool:
        """True if `value` (already of the right type) lies in the allowed range of this key."""
        if self.choices:
            return value in self.choices
        if isinstance(value, str | bool):
            return True
        if isinstance(value, list):
            return all(math.isfinite(v) for v in value)
        if value in self.also:
            return True
        if not math.isfinite(value):
            return False
        lo_ok = self.lo is None or value > self.lo or (value == self.lo and not self.lo_open)
        hi_ok = self.hi is None or value < self.hi or (value == self.hi and not self.hi_open)
        return lo_ok and hi_ok


def _num(x: float) -> str:
    return f"{x:g}"


_POS = dict(lo=0.0, lo_open=True)
_MPA, _GPA, _DEG = 1e6, 1e9, math.pi / 180.0  # user unit -> SI

DEFAULTS: dict[str, dict[str, Key]] = {
    "meta": {
        "name": Key("default", "", "Run label; a case file without it is named after the file."),
        "description": Key("", "", "Free text, copied into the outputs."),
    },
    "specimen": {
        "width_mm": Key(50.0, "mm", "Table 1 of the paper (50 x 100 mm).", **_POS),
        "height_mm": Key(100.0, "mm", "Table 1 of the paper; the load is vertical.", **_POS),
        "dx_mm": Key(
            1.0,
            "mm",
            "5,000 particles: CPU-sized; the paper's 0.5 mm (~20,000) is a resolution study.",
            **_POS,
            note="<= min(width_mm, height_mm) / 4 and dividing width_mm and height_mm",
        ),
    },
    "flaws": {  # one [[flaws]] entry; defaults of a key left out of an entry
        "length_mm": Key(14.0, "mm", "Section 5.1: 14 mm flaw, tip to tip.", **_POS),
        "width_mm": Key(
            2.0,
            "mm",
            "Section 5.1: 2.0 mm aperture.",
            **_POS,
            note="[dx_mm, length_mm] (thinner removes no particle row reliably)",
        ),
        "angle_deg": Key(
            45.0,
            "deg",
            "Section 5.1.2: 45 deg from the horizontal, counter-clockwise positive.",
            lo=-180.0,
            hi=180.0,
        ),
        "centre_mm": Key(
            [25.0, 50.0],
            "mm",
            "Specimen centre, [x, y] from the bottom-left corner.",
            note="whole flaw >= 2 dx_mm from every edge, no overlap with another flaw",
        ),
    },
    "material": {
        "density_kg_m3": Key(2410.0, "kg/m^3", "Table 1 (sandstone, Yang et al.).", lo=100.0,
                             hi=25000.0, param="density_kg_m3"),
        "bulk_modulus_GPa": Key(3.31, "GPa", "Table 1.", lo=0.0, lo_open=True, hi=1000.0,
                                note="with shear_modulus_GPa: Poisson ratio in (-1, 0.5)",
                                    param="bulk_modulus_pa", si=_GPA),
        "shear_modulus_GPa": Key(2.5, "GPa", "Table 1 (E 5.99 GPa, nu 0.198).", lo=0.0,
                                 lo_open=True, hi=1000.0, param="shear_modulus_pa", si=_GPA),
        "cohesion_MPa": Key(15.0, "MPa", "Table 1.", lo=0.0, lo_open=True, hi=1000.0,
                            param="cohesion_pa", si=_MPA),
        "residual_cohesion_MPa": Key(
            1.5, "MPa", "Not in the paper: 10 % of the cohesion.", lo=0.0, hi=1000.0,
            note="<= cohesion_MPa", param="residual_cohesion_pa", si=_MPA,
        ),
        "friction_angle_deg": Key(45.0, "deg", "Table 1.", lo=0.0, hi=90.0, hi_open=True,
                                  param="friction_angle_rad", si=_DEG),
        "dilatancy_angle_deg": Key(
            0.0, "deg", "Not in the paper: non-associated, no dilatancy.", lo=0.0,
            note="<= friction_angle_deg", param="dilatancy_angle_rad", si=_DEG,
        ),
        "softening_threshold": Key(
            0.003, "1", "Not in the paper: plastic strain at which c reaches c_R (eq. 20).",
            lo=0.0, lo_open=True, hi=1.0, param="softening_threshold",
        ),
        "weibull_log10_k": Key(
            29.0,
            "log10(m^-3)",
            "Not in the paper: with m = 9, GK tensile strength ~7 MPa at 2/s; gives mixed "
            "tensile wing + shear cracking on the 45 deg case (10^32: pure splitting).",
            lo=0.0,
            hi=100.0, param="weibull_log10_k",
        ),
        "weibull_m": Key(9.0, "1", "Not in the paper: Weibull modulus, typical of rock (6-12).",
                         lo=0.0, lo_open=True, hi=100.0, param="weibull_m"),
        "heterogeneity": Key(
            "none",
            "",
            "'none': the paper's continuum Grady-Kipp (eq. 24); 'weibull': one flaw per "
            "particle, activation strain (E / (k V))^(1/m), E drawn for the seed "
            "(docs/heterogeneity.md).",
            choices=("none", "weibull"), model="heterogeneity",
        ),
        "seed": Key(0, "", "Seed of the per-particle flaw draws (heterogeneity 'weibull').",
                    lo=0, hi=1e9),
    },
    "loading": {
        "platen_speed_m_s": Key(0.2, "m/s", "Section 5.1.1: top platen at 0.2 m/s.", **_POS,
                                param="platen_speed_m_s"),
        "platen_friction": Key(0.3, "1", "Not in the paper (it studies 0.1-0.9): mid value.",
                               lo=0.0, hi=2.0, param="platen_friction"),
        "final_strain": Key(0.012, "1", "Elastically ~75 MPa (E' = 6.24 GPa): past the peak.",
                            lo=0.0, lo_open=True, hi=0.2),
        "ramp_transit_times": Key(
            4.0, "1", "Velocity ramp = this * height / c_l: a few wave transits, no shock.",
            lo=0.0,
        ),
    },
    "model": {
        "plasticity": Key(True, "", "Drucker-Prager shear failure (eqs. 18-22).",
                          model="plasticity"),
        "damage": Key(True, "", "Grady-Kipp tensile damage (eqs. 23-25).", model="damage"),
        "friction": Key(True, "", "Coulomb friction at the platens (eq. 27).", model="friction"),
        "artificial_stress": Key(True, "", "Monaghan/Gray artificial stress: no tensile clumping.",
                                 model="artificial_stress"),
        "artificial_stress_where": Key(
            "tension",
            "",
            "'tension': only where the mean stress is tensile or the particle is damaged (full at "
            "D = 0.5), so intact rock in compression is unbiased; 'all': every tensile principal "
            "stress (Monaghan/Gray, the earlier form).",
            choices=("tension", "all"),
            model="artificial_stress_where",
        ),
        "damage_length_mm": Key(
            0.0,
            "mm",
            "Non-local length l_c of the carried tensile strain that drives the Grady-Kipp "
            "damage (n = round(l_c^2 / h^2 - 1) kernel passes, docs/failure.md); 0 = local (the "
            "paper). 1.84 makes dx 1 and 0.5 mm agree (1 and 7 passes); no pass, the local "
            "law, while h > l_c / sqrt(1.5).",
            lo=0.0, note="<= min(width_mm, height_mm) / 4",
        ),
        "xsph": Key(True, "", "XSPH velocity smoothing (eq. 17, sign corrected).", model="xsph"),
        "tension": Key(
            "paper",
            "",
            "'paper': DP only where I1 < 0; 'cap': DP everywhere with Bui's tension cap.",
            choices=("paper", "cap"), model="tension",
        ),
        "sharpness": Key(0.0, "1", "0 = hard switches (the paper); > 0 = smooth, for gradients.",
                         lo=0.0),
        "platen_boundary": Key(
            "ghost",
            "",
            "'ghost': mirror particles across the platens + penalty backstop (docs/platens.md); "
            "'penalty': the paper's penalty contact only.",
            choices=("ghost", "penalty"), model="platen_boundary",
        ),
    },
    "numerics": {
        "h_over_dx": Key(1.3, "1", "Smoothing length h = 1.3 dx (design range 1.2-1.5).", lo=1.0,
                         hi=2.0, model="h_over_dx"),
        "cfl": Key(0.3, "1", "dt = cfl * h / (c_l + platen speed); 0.3 is the usual SPH choice.",
                   lo=0.0, lo_open=True, hi=0.5),
        "dtype": Key("float32", "", "float32 is fast; positions as X0 + u keep its digits.",
                     choices=("float32", "float64"), model="dtype"),
        "record_every": Key(20, "steps", "Curve sample spacing: ~1,300 points per default run.",
                            lo=1, model="record_every"),
        "neighbour_capacity": Key(
            0, "", "0 = automatic: 1.2 x the lattice count within 2h + skin, multiple of 4.",
            lo=4, also=(0,),
        ),
        "skin_over_dx": Key(
            0.1, "dx", "Neighbour-list skin: list radius 2h + skin, rebuilt when a particle has "
            "moved skin / 2; a build whose rows do not fit the table keeps half or a quarter "
            "of it and rebuilds sooner (a speed setting: no pair within 2h is ever missed).",
            lo=0.0, lo_open=True, hi=2.0, model="skin_over_dx",
        ),
        "av_alpha": Key(1.0, "1", "Monaghan artificial viscosity alpha (~1).", lo=0.0,
                        param="av_alpha"),
        "av_beta": Key(1.0, "1", "Monaghan artificial viscosity beta (1-2).", lo=0.0,
                       param="av_beta"),
        "artificial_stress_eps": Key(0.3, "1", "Monaghan/Gray artificial stress epsilon (~0.3).",
                                     lo=0.0, hi=1.0, param="artificial_stress_eps"),
        "xsph_eps": Key(0.5, "1", "XSPH epsilon (0.5 is common).", lo=0.0, hi=1.0,
                        param="xsph_eps"),
        "contact_chi": Key(0.5, "1", "Platen penalty relaxation chi in f_n (eq. 28), in [0, 1).",
                           lo=0.0, hi=1.0, hi_open=True, param="contact_chi"),
        "chunk_steps": Key(500, "steps", "Host checks (progress, overflow, NaN) every 500 steps.",
                           lo=1, note="a multiple of record_every"),
    },
}

SECTIONS: tuple[str, ...] = tuple(DEFAULTS)

DEFAULT_FLAWS: list[dict[str, Value]] = [
    {key: copy.deepcopy(spec.default) for key, spec in DEFAULTS["flaws"].items()}
]


def key(path: str) -> Key:
    """The `Key` of 'section.key' (ValueError naming the known keys otherwise)."""
    section, _, name = path.partition(".")
    if section not in DEFAULTS or name not in DEFAULTS[section]:
        raise ValueError(f"case key {path!r} is unknown: allowed section.key of "
                         + ", ".join(SECTIONS))
    return DEFAULTS[section][name]


def param_keys() -> dict[str, tuple[str, str, Key]]:
    """Params field -> (section, key, Key) for every case key that sets a Params field."""
    return {s.param: (sec, k, s) for sec, keys in DEFAULTS.items() for k, s in keys.items()
            if s.param}


def model_keys() -> dict[str, tuple[str, str, Key]]:
    """Model field -> (section, key, Key) for every case key that sets a Model field as is."""
    return {s.model: (sec, k, s) for sec, keys in DEFAULTS.items() for k, s in keys.items()
            if s.model}


def markdown_tables() -> str:
    """The defaults as one Markdown table per section (the tables of docs/defaults.md)."""
    out: list[str] = []
    for section, keys in DEFAULTS.items():
        title = "[[flaws]] (one entry)" if section == "flaws" else f"[{section}]"
        out += [f"### `{title}`", "", "| key | default | unit | allowed | why |",
                "|---|---|---|---|---|"]
        for key, spec in keys.items():
            default = spec.default
            shown = str(default).lower() if isinstance(default, bool) else repr(default)
            shown = shown.replace("'", '"')
            out.append(f"| `{key}` | `{shown}` | {spec.unit or '-'} | {spec.allowed()} | "
                       f"{spec.why} |")
        out.append("")
    return "\n".join(out)
