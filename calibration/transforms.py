"""Fit parameters: case-file names, units, bounds and unconstrained (latent) coordinates.

A fit parameter is named by its case-file key (`cohesion_MPa`, `weibull_m`, ...) and carries a
value in the user's unit (MPa, degrees, fractions, log10(m^-3)). The optimiser works on a latent
vector z (one unconstrained real per parameter):

* `sigmoid` (both bounds finite): x = lo + (hi - lo) sigmoid(z). Near the lower bound (x << hi,
  the usual case: cohesion 15 MPa in (0, 1000]) this is x ~ lo + (hi - lo) e^z, i.e. a log
  coordinate, so a latent step is a relative change of x.
* `softplus` (lower bound only): x = lo + scale softplus(z).
* `identity`: x = lo_shift + scale z (no bound).

`log10 k` is already a log parameter and is bounded linearly by sigmoid. Everything here is
jnp-traceable except the host-side constructors; `apply` writes the SI values into `Params`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from calibration import tensile
from rocksph_jax.case import schema
from rocksph_jax.sph.state import Model, Params

__all__ = ["ParamSpec", "PARAMETERS", "FIT_KEYS", "spec", "specs", "to_latent", "from_latent",
           "from_latent_np", "SpecArrays", "spec_arrays", "apply", "user_to_si", "si_to_user",
           "latent_slope", "params_value", "parse_assignments", "case_entries"]

Kind = Literal["sigmoid", "softplus", "identity"]


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """One fit parameter. `name` is the case key ([material] or [loading]), `field` the Params
    entry it sets, `unit` the user's unit, `si_factor` the factor user -> SI (deg -> rad for
    angles), [`lo`, `hi`] the bounds in user units, `kind` the latent transform, `scale` the
    user-unit scale of `softplus`/`identity`, `ref_rate_1_s` the strain rate of the tensile
    strength (1/s; 0: each run's own axial strain rate; a joint fit shares one rate)."""

    name: str
    field: str
    section: str
    unit: str
    si_factor: float
    lo: float
    hi: float
    kind: Kind = "sigmoid"
    scale: float = 1.0
    ref_rate_1_s: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("sigmoid", "softplus", "identity"):
            raise ValueError(f"{self.name}: transform {self.kind!r} is out of range: allowed "
                             "'sigmoid', 'softplus', 'identity'")
        if self.kind == "sigmoid" and not (math.isfinite(self.lo) and math.isfinite(self.hi)
                                           and self.lo < self.hi):
            raise ValueError(f"{self.name}: bounds [{self.lo}, {self.hi}] are out of range: "
                             "allowed finite lo < hi for a sigmoid transform")
        if self.scale <= 0:
            raise ValueError(f"{self.name}: scale = {self.scale} is out of range: allowed > 0")

    def with_bounds(self, lo: float | None = None, hi: float | None = None) -> ParamSpec:
        """A copy with narrower (or other) bounds in user units."""
        return dataclasses.replace(self, lo=self.lo if lo is None else float(lo),
                                   hi=self.hi if hi is None else float(hi))


# The case keys a fit may vary. Field, unit, factor user -> SI and bounds are the case key's own
# (rocksph_jax.case.schema), open ends kept open by the sigmoid; residual cohesion <= cohesion is
# not enforced here (the fit reports it).
FIT_KEYS: tuple[str, ...] = (
    "material.cohesion_MPa", "material.residual_cohesion_MPa", "material.friction_angle_deg",
    "material.softening_threshold", "material.weibull_log10_k", "material.weibull_m",
    "loading.platen_friction",
)


def _from_schema(path: str) -> ParamSpec:
    section, _, name = path.partition(".")
    k = schema.key(path)
    return ParamSpec(name, k.param, section, k.unit, k.si, float(k.lo), float(k.hi))


PARAMETERS: dict[str, ParamSpec] = {p.name: p for p in map(_from_schema, FIT_KEYS)}
# Grady-Kipp tensile strength at the run's axial strain rate (calibration/tensile.py): not a case
# key; it sets weibull_log10_k from it and m, the identifiable form of (log10 k, m)
PARAMETERS["tensile_strength_MPa"] = ParamSpec("tensile_strength_MPa", tensile.FIELD, "material",
                                               "MPa", 1e6, 0.0, 1000.0)


def spec(name: str) -> ParamSpec:
    """The `ParamSpec` of a case key; ValueError naming the allowed keys otherwise."""
    if name not in PARAMETERS:
        raise ValueError(f"fit parameter {name!r} is not supported: allowed "
                         + ", ".join(PARAMETERS))
    return PARAMETERS[name]


def specs(names: Sequence[str]) -> tuple[ParamSpec, ...]:
    """Specs of several names (no duplicates)."""
    names = [n.strip() for n in names]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"fit parameters {dup} are given more than once")
    if not names:
        raise ValueError("no fit parameter given: allowed " + ", ".join(PARAMETERS))
    if {"tensile_strength_MPa", "weibull_log10_k"} <= set(names):
        raise ValueError("fit parameters tensile_strength_MPa and weibull_log10_k: give one of "
                         "them (the tensile strength sets log10 k)")
    return tuple(spec(n) for n in names)


def _check_inside(s: ParamSpec, x: float) -> None:
    if not math.isfinite(x):
        raise ValueError(f"{s.name} = {x!r} is not finite")
    if s.kind == "sigmoid" and not (s.lo < x < s.hi):
        raise ValueError(f"{s.name} = {x!r} {s.unit} is out of range: allowed ({s.lo:g}, "
                         f"{s.hi:g}) (strictly inside the fit bounds)")
    if s.kind == "softplus" and not x > s.lo:
        raise ValueError(f"{s.name} = {x!r} {s.unit} is out of range: allowed > {s.lo:g}")


def to_latent(spec_list: Sequence[ParamSpec], values: Sequence[float]) -> np.ndarray:
    """User-unit values -> latent z (float64 numpy, host side; the inverse of `from_latent`)."""
    z = []
    for s, x in zip(spec_list, values, strict=True):
        x = float(x)
        _check_inside(s, x)
        if s.kind == "sigmoid":
            f = (x - s.lo) / (s.hi - s.lo)
            z.append(math.log(f) - math.log1p(-f))
        elif s.kind == "softplus":
            y = (x - s.lo) / s.scale
            z.append(y + math.log(-math.expm1(-y)))  # inverse softplus, stable for large y
        else:
            z.append((x - s.lo) / s.scale)
    return np.asarray(z, np.float64)


_KIND_CODE = {"sigmoid": 0, "softplus": 1, "identity": 2}


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SpecArrays:
    """The numbers of a spec tuple as traced arrays (P,), so that fits with other bounds or
    transforms on the same Params fields reuse one compiled function: kind code (0 sigmoid,
    1 softplus, 2 identity), lo, hi, scale (user units), si_factor (user -> SI), ref_rate
    (1/s, the tensile strength's rate; 0: the run's own)."""

    kind: jax.Array
    lo: jax.Array
    hi: jax.Array
    scale: jax.Array
    si_factor: jax.Array
    ref_rate: jax.Array


def spec_arrays(spec_list: Sequence[ParamSpec], dtype=None) -> SpecArrays:
    """`SpecArrays` of a spec tuple (infinite bounds stored as 0: unused by their transform)."""
    fin = lambda v: v if math.isfinite(v) else 0.0  # noqa: E731
    col = lambda f: jnp.asarray([fin(f(s)) for s in spec_list], dtype)  # noqa: E731
    return SpecArrays(kind=jnp.asarray([_KIND_CODE[s.kind] for s in spec_list], jnp.int32),
                      lo=col(lambda s: s.lo), hi=col(lambda s: s.hi),
                      scale=col(lambda s: s.scale), si_factor=col(lambda s: s.si_factor),
                      ref_rate=col(lambda s: s.ref_rate_1_s))


def from_latent(spec_list: Sequence[ParamSpec] | SpecArrays, z: jax.Array) -> jax.Array:
    """Latent z (P,) -> user-unit values (P,); jnp, differentiable."""
    sa = spec_list if isinstance(spec_list, SpecArrays) else spec_arrays(spec_list, z.dtype)
    sig = sa.lo + (sa.hi - sa.lo) * jax.nn.sigmoid(z)
    soft = sa.lo + sa.scale * jax.nn.softplus(z)
    ident = sa.lo + sa.scale * z
    return jnp.where(sa.kind == 0, sig, jnp.where(sa.kind == 1, soft, ident))


def from_latent_np(spec_list: Sequence[ParamSpec], z: np.ndarray) -> np.ndarray:
    """Host twin of `from_latent` in float64 numpy (exact digits whatever jax's precision)."""
    out = []
    for s, zi in zip(spec_list, np.asarray(z, np.float64), strict=True):
        if s.kind == "sigmoid":  # the stable form: exp of a non-positive number only
            e = math.exp(-abs(zi))
            out.append(s.lo + (s.hi - s.lo) * (1.0 / (1.0 + e) if zi >= 0 else e / (1.0 + e)))
        elif s.kind == "softplus":
            out.append(s.lo + s.scale * float(np.logaddexp(0.0, zi)))
        else:
            out.append(s.lo + s.scale * zi)
    return np.asarray(out, np.float64)


def latent_slope(spec_list: Sequence[ParamSpec], z: np.ndarray) -> np.ndarray:
    """d x / d z (user units per latent unit), host side, (P,)."""
    out = []
    for s, zi in zip(spec_list, np.asarray(z, np.float64), strict=True):
        if s.kind == "sigmoid":
            sg = 1.0 / (1.0 + math.exp(-zi))
            out.append((s.hi - s.lo) * sg * (1.0 - sg))
        elif s.kind == "softplus":
            out.append(s.scale / (1.0 + math.exp(-zi)))
        else:
            out.append(s.scale)
    return np.asarray(out)


def user_to_si(s: ParamSpec, x):
    """User unit -> SI (Pa, rad, 1)."""
    return x * s.si_factor


def si_to_user(s: ParamSpec, x):
    """SI -> user unit."""
    return x / s.si_factor


def apply(params: Params, fields: Sequence[str], values_si: jax.Array,
          model: Model | None = None, ref_rates: jax.Array | None = None) -> Params:
    """`params` with the Params `fields` set to the SI values (P,) (traceable). The pseudo
    field `tensile.FIELD` (needs `model`) sets weibull_log10_k last, from the new m, at the
    strain rate `ref_rates[i]` (1/s; 0 or None: the run's own axial strain rate)."""
    changes = {}
    for i, f in enumerate(fields):
        if f != tensile.FIELD:
            changes[f] = jnp.asarray(values_si[i], getattr(params, f).dtype)
    params = params.replace(**changes)
    if tensile.FIELD in fields:
        if model is None:
            raise ValueError("tensile_strength_MPa: the Model (specimen height) is needed")
        i = list(fields).index(tensile.FIELD)
        rate = None if ref_rates is None else ref_rates[i]
        params = tensile.apply_strength(model, params, values_si[i], rate)
    return params


def params_value(params: Params, spec_list: Sequence[ParamSpec], model: Model | None = None
                 ) -> np.ndarray:
    """The current user-unit values of the fit parameters in `params` (host, float64); the
    tensile strength needs `model`."""
    def si(s):
        if s.field == tensile.FIELD:
            return float(tensile.params_strength_pa(model, params, s.ref_rate_1_s or None))
        return float(getattr(params, s.field))
    return np.asarray([si_to_user(s, si(s)) for s in spec_list])


def case_entries(s: ParamSpec, value: float, params: Params) -> dict[str, float]:
    """The case keys (in section `s.section`) that a fitted value sets: {s.name: value} for a
    case key; the tensile strength sets weibull_log10_k (from `params`, the fitted Params)."""
    if s.field == tensile.FIELD:
        return {"weibull_log10_k": float(params.weibull_log10_k)}
    return {s.name: float(value)}


def parse_assignments(items: Sequence[str], allowed: Mapping[str, ParamSpec] = PARAMETERS
                      ) -> dict[str, float]:
    """['cohesion_MPa=12', ...] -> {'cohesion_MPa': 12.0} with named errors."""
    out: dict[str, float] = {}
    for text in items:
        name, sep, value = text.partition("=")
        name = name.strip()
        if not sep:
            raise ValueError(f"--start {text!r}: expected NAME=VALUE")
        if name not in allowed:
            raise ValueError(f"--start {text!r}: unknown parameter {name!r}; allowed "
                             + ", ".join(allowed))
        try:
            out[name] = float(value)
        except ValueError:
            raise ValueError(f"--start {text!r}: cannot read {value.strip()!r} as a "
                             "number") from None
    return out
