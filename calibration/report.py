"""The fit report: honest intervals, identifiability warnings and the lmfit-style table.

At the fitted latent point z* (the optimiser's own coordinate: a logit of the bounded value,
close to ln x for a value far below its upper bound) the residual Jacobian J = dr/dz (M, P) is
well scaled. With the loss read as chi^2 = |r|^2 of residuals of unknown common variance
(scipy `curve_fit(absolute_sigma=False)`, lmfit `scale_covar=True`), the Laplace covariance in
z is  C_z = redchi (J^T J)^-1,  redchi = chi^2 / (M - P). A parameter's interval is the image of
z_i +- level sqrt(C_z,ii) under the transform (asymmetric in physical units, always inside the
bounds), widened to span z_i + delta_i +- level sqrt(C_z,ii) as well where the fit is short of
its quadratic model's minimum by the Gauss-Newton step delta (below); its std is the
delta-method value (dx/dz) sqrt(C_z,ii).
In an ensemble fit the residuals are already in units of their noise model's sigma
(calibration/ensemble.py): C_z = max(1, redchi) (J^T J)^-1 (`absolute_sigma=True`).

A parameter's interval is reported as unbounded (None) with a warning when

* it is at a bound: |z_i| > AT_BOUND_Z (the sigmoid within 4.5e-5 of the range's end), the
  Gaussian approximation does not hold there; or its interval reaches that far (the bounds,
  not the data, would end it);
* its correlation with another parameter exceeds CORR_MAX in magnitude (only a combination is
  determined: see `combinations`);
* it has a weight > WEAK_WEIGHT in a singular vector of the column-normalised Jacobian whose
  singular value is below s_max / COND_MAX (the condition number exceeds COND_MAX);
* it does not change the curve at all (zero Jacobian column);
* the fit is not at a minimum in it: the Gauss-Newton step of the local quadratic model,
  delta = -(J^T J)^-1 J^T r, moves it by more than GN_STEP_MAX of its own sigma (a fit that
  stalled on a rough loss or stopped at the iteration limit: the interval would be centred on a
  point that is not the minimum of the model it is computed from). Below that the interval
  spans both centres, z_i and z_i + delta_i, each +- level sigma (a fit at the iteration limit
  0.87 sigma short of the minimum in the tensile strength otherwise missed the truth by
  0.11 sigma, docs/calibration.md);
* another evaluated point (a search's samples, another restart's fit, a profile's refits)
  lies outside its interval and fits the curve as well: loss within level^2 of the fit's in
  the same chi^2 scale (`other_minima`, the likelihood-ratio region at that level reaches
  beyond the Laplace interval: another minimum, or a loss far from quadratic).

`combinations` lists the right singular vectors of the Jacobian in the coordinates a user reads
(d ln x for a positive parameter, d x for one already logarithmic, e.g. log10 k), each with the
1-sigma width of the data along it: a small singular value names the combination the curve
cannot see.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from calibration import transforms

__all__ = ["CORR_MAX", "COND_MAX", "AT_BOUND_Z", "WEAK_WEIGHT", "GN_STEP_MAX", "uncertainty",
           "unbound", "other_minima", "format_report", "log_coordinate"]

CORR_MAX = 0.99
GN_STEP_MAX = 1.0  # sigma: a Laplace interval needs the fit at the minimum of its quadratic model
COND_MAX = 1e3
AT_BOUND_Z = 10.0
WEAK_WEIGHT = 0.3


def log_coordinate(spec: transforms.ParamSpec) -> bool:
    """True where a parameter is itself logarithmic (unit 'log10(...)'): its combinations are
    read in d x, the others in d ln x."""
    return spec.unit.startswith("log10")


def _at_bound(spec: transforms.ParamSpec, z: float) -> bool:
    if spec.kind == "sigmoid":
        return abs(z) > AT_BOUND_Z
    if spec.kind == "softplus":
        return z < -AT_BOUND_Z
    return False


def _weak_params(Jz: np.ndarray) -> tuple[float, set[int], np.ndarray]:
    """(condition number of the column-normalised Jacobian, indices of the parameters in its
    weak directions, the normalised singular values)."""
    norms = np.linalg.norm(Jz, axis=0)
    Jn = Jz / np.where(norms > 0, norms, 1.0)
    _, sv, vt = np.linalg.svd(Jn, full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    weak: set[int] = set()
    for s, v in zip(sv, vt, strict=True):
        if not s > sv[0] / COND_MAX:
            weak |= {int(i) for i in np.flatnonzero(np.abs(v) > WEAK_WEIGHT)}
    return cond, weak, sv


def _combinations(specs, x: np.ndarray, Jz: np.ndarray, slope: np.ndarray,
                  redchi: float) -> list[dict[str, Any]]:
    coord = np.where([log_coordinate(s) for s in specs], 1.0, np.where(x != 0, x, 1.0))
    Ju = Jz / np.where(slope != 0, slope, 1.0) * coord  # per d ln x (or d x for log params)
    _, sv, vt = np.linalg.svd(Ju, full_matrices=False)
    out = []
    for s, v in zip(sv, vt, strict=True):
        v = v * np.sign(v[np.argmax(np.abs(v))])
        terms = [(("d " if log_coordinate(sp) else "d ln ") + sp.name, float(c))
                 for sp, c in zip(specs, v, strict=True)]
        out.append({"singular_value": float(s), "vector": {n: c for n, c in terms},
                    "std": float(math.sqrt(redchi) / s) if s > 0 else math.inf,
                    "text": " ".join(f"{c:+.3f} {n}" for n, c in terms if abs(c) >= 0.05)})
    return out


def _gauss_newton_step(jtj_inv: np.ndarray, Jz: np.ndarray, r: np.ndarray,
                       sd_z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Gauss-Newton step delta = -(J^T J)^+ J^T r (P,) in z (jtj_inv the pseudo-inverse)
    and |delta_i| / sigma_i (P,), sigma the Laplace std in z; 0 where sigma is 0 (no data)."""
    delta = -jtj_inv @ (Jz.T @ r)
    return delta, np.where(sd_z > 0, np.abs(delta) / np.where(sd_z > 0, sd_z, 1.0), 0.0)


def uncertainty(specs, z: np.ndarray, r: np.ndarray, Jz: np.ndarray,
                level: float = 3.0, absolute_sigma: bool = False) -> dict[str, Any]:
    """Intervals, flags and warnings at latent z from residuals r (M,) and dr/dz (M, P).

    `absolute_sigma`: the residuals are already divided by their noise model's sigma (an
    ensemble fit), so C_z = max(1, redchi) (J^T J)^-1 (inflated only where the fit is worse
    than the noise model) instead of redchi (J^T J)^-1.

    Returns (JSON-ready): chi2, redchi, dof, n_residuals, level, condition_number, correlation
    (P, P), and per parameter (lists in spec order) value, std (user units or None), interval
    ([lo, hi] at `level` sigma or None), at_bound, flags (reasons); warnings (lines);
    combinations (see the module doc).
    """
    z = np.asarray(z, np.float64)
    m, p = Jz.shape
    x = transforms.from_latent_np(specs, z)
    slope = transforms.latent_slope(specs, z)
    chi2 = float(r @ r)
    # rows of a zero-weight term (all-zero residual and Jacobian) carry no data
    m = int(np.count_nonzero(np.any(Jz != 0, axis=1) | (np.asarray(r) != 0)))
    dof = max(m - p, 1)
    redchi = chi2 / dof
    scale = max(1.0, redchi) if absolute_sigma else redchi
    jtj_inv = np.linalg.pinv(Jz.T @ Jz, rcond=1e-15, hermitian=True)
    covz = scale * jtj_inv
    sd_z = np.sqrt(np.maximum(np.diag(covz), 0.0))
    corr = np.clip(covz / np.outer(np.where(sd_z > 0, sd_z, 1.0), np.where(sd_z > 0, sd_z, 1.0)),
                   -1.0, 1.0)
    cond, weak, _ = _weak_params(Jz)
    flags: list[list[str]] = [[] for _ in range(p)]
    warnings: list[str] = []
    delta, gn_sigma = _gauss_newton_step(jtj_inv, Jz, r, sd_z)
    for i, s in enumerate(specs):
        if _at_bound(s, z[i]):
            flags[i].append("at bound")
            warnings.append(f"{s.name} = {x[i]:.6g} {s.unit} is at a bound of [{s.lo:g}, "
                            f"{s.hi:g}]: its interval is not determined")
        if not np.any(Jz[:, i]):
            flags[i].append("no effect")
            warnings.append(f"{s.name} does not change the fitted curve: not determined")
    for i in range(p):
        for j in range(i + 1, p):
            if abs(corr[i, j]) > CORR_MAX:
                for k in (i, j):
                    flags[k].append(f"|corr| > {CORR_MAX:g}")
                warnings.append(f"{specs[i].name} and {specs[j].name} are correlated "
                                f"{corr[i, j]:+.4f} (|corr| > {CORR_MAX:g}): only a combination "
                                "is determined")
    for i, s in enumerate(specs):
        if gn_sigma[i] > GN_STEP_MAX:
            flags[i].append("not at a minimum")
            warnings.append(f"{s.name}: the fit is {gn_sigma[i]:.3g} sigma from the minimum of "
                            f"its local quadratic model (Gauss-Newton step; > {GN_STEP_MAX:g}): "
                            "not a stationary point, its interval is not determined")
    if cond > COND_MAX:
        names = [specs[i].name for i in sorted(weak)]
        warnings.append(f"Jacobian condition number {cond:.3g} > {COND_MAX:g} (columns "
                        f"normalised): weakly determined direction(s) in {names}")
        for i in weak:
            flags[i].append(f"condition > {COND_MAX:g}")
    std, interval = [], []
    for i, s in enumerate(specs):
        if flags[i]:
            std.append(None)
            interval.append(None)
            continue
        # around the fit and around its quadratic model's minimum (<= GN_STEP_MAX sigma off)
        lo, hi = min(z[i], z[i] + delta[i]), max(z[i], z[i] + delta[i])
        ends_z = np.array([lo - level * sd_z[i], hi + level * sd_z[i]])
        if any(_at_bound(s, e) for e in ends_z):
            flags[i].append("interval at bound")
            warnings.append(f"{s.name}: its {level:g}-sigma interval reaches a bound of "
                            f"[{s.lo:g}, {s.hi:g}]: the bounds, not the data, end it; not "
                            "determined")
            std.append(None)
            interval.append(None)
            continue
        ends = transforms.from_latent_np((s, s), ends_z)
        std.append(float(abs(slope[i]) * sd_z[i]))
        interval.append([float(min(ends)), float(max(ends))])
    return {"names": [s.name for s in specs], "units": [s.unit for s in specs],
            "values": x.tolist(), "std": std, "interval": interval, "level": level,
            "at_bound": ["at bound" in f for f in flags], "flags": flags, "warnings": warnings,
            "chi2": chi2, "redchi": redchi, "dof": dof, "n_residuals": m,
            "condition_number": cond, "correlation": corr.tolist(),
            "covariance_scale": scale, "absolute_sigma": bool(absolute_sigma),
            "gauss_newton_step_sigma": gn_sigma.tolist(),
            "combinations": _combinations(specs, x, Jz, slope, scale),
            "thresholds": {"corr_max": CORR_MAX, "cond_max": COND_MAX, "gn_step_max": GN_STEP_MAX,
                           "at_bound_latent": AT_BOUND_Z, "weak_weight": WEAK_WEIGHT}}


def unbound(rep: dict[str, Any], i: int, flag: str) -> None:
    """Report parameter i of `uncertainty`'s dict `rep` unbounded after the fact (in place):
    std and interval None, `flag` added to its flags (a check that needs more than J)."""
    rep["flags"][i].append(flag)
    rep["std"][i], rep["interval"][i] = None, None


def other_minima(rep: dict[str, Any], values: np.ndarray, losses: np.ndarray) -> list[int]:
    """Flag (in place) the parameters of `rep` (`uncertainty`'s dict at the fit) whose interval
    excludes an evaluated point, values (E, P) in user units with losses (E,), that fits as
    well: (loss - chi2) / covariance_scale <= level^2, i.e. inside the likelihood-ratio region
    of the report's level. Returns the indices flagged (unbounded, with a warning each)."""
    values = np.asarray(values, np.float64).reshape(-1, len(rep["names"]))
    losses = np.asarray(losses, np.float64)
    dchi2 = (losses - rep["chi2"]) / rep["covariance_scale"]
    near = np.isfinite(dchi2) & (dchi2 <= rep["level"] ** 2)
    flagged = []
    for i, (name, unit) in enumerate(zip(rep["names"], rep["units"], strict=True)):
        iv = rep["interval"][i]
        if iv is None:
            continue
        outside = near & ((values[:, i] < iv[0]) | (values[:, i] > iv[1]))
        if not np.any(outside):
            continue
        k = int(np.flatnonzero(outside)[np.argmin(dchi2[outside])])
        rep["warnings"].append(
            f"{name}: an evaluated point with {name} = {values[k, i]:.5g} {unit}, outside its "
            f"interval [{iv[0]:.5g}, {iv[1]:.5g}], fits the curve as well (delta chi^2 "
            f"{dchi2[k]:+.3g} <= {rep['level'] ** 2:g}): the likelihood region reaches beyond "
            "the Laplace interval (another minimum, or a loss far from quadratic); its "
            "interval is not determined")
        unbound(rep, i, "another minimum")
        flagged.append(i)
    _partners(rep, flagged)
    return flagged


# The Grady-Kipp pair: from one loading rate a curve can have two minima in (strength, m) with
# the same fit (docs/calibration.md: the tiny twin's m +71 % / tensile strength +7.2 % and the
# truth, delta chi^2 0.2); where one of them has another minimum, the other's interval is
# that of one basin and need not hold at the other, which no evaluated point may have reached.
TENSILE_PARTNERS = {"weibull_m": ("tensile_strength_MPa", "weibull_log10_k"),
                    "tensile_strength_MPa": ("weibull_m",), "weibull_log10_k": ("weibull_m",)}


def _partners(rep: dict[str, Any], flagged: list[int]) -> None:
    """Unbound (in place, with a warning) the Grady-Kipp partners of a parameter flagged for
    another minimum (`TENSILE_PARTNERS`); appended to `flagged`."""
    names = list(rep["names"])
    for i in list(flagged):
        for other in TENSILE_PARTNERS.get(names[i], ()):
            j = names.index(other) if other in names else None
            if j is None or rep["interval"][j] is None:
                continue
            rep["warnings"].append(
                f"{other}: {names[i]} has another minimum that fits as well, and the "
                f"Grady-Kipp pair can fit it with another {other} (from one curve, two such "
                "minima are common); its interval (of this minimum only) is not determined")
            unbound(rep, j, "another minimum of its Grady-Kipp partner")
            flagged.append(j)


def format_report(rep: dict[str, Any], start: np.ndarray, specs) -> str:
    """The printed table (value, std or 'unbounded', interval, start, bounds, at bound), chi^2,
    reduced chi^2, the correlation matrix, the combinations and the warnings."""
    lv = rep["level"]
    lines = [f"{'parameter':<24}{'value':>12}  {'std':>11}  {f'{lv:g}-sigma interval':<25}"
             f"{'start':>10}  {'bounds':<16}at bound"]
    for i, s in enumerate(specs):
        sd = rep["std"][i]
        iv = rep["interval"][i]
        lines.append(f"{s.name:<24}{rep['values'][i]:>12.6g}  "
                     f"{('unbounded' if sd is None else f'{sd:.3g}'):>11}  "
                     f"{('unbounded' if iv is None else f'[{iv[0]:.5g}, {iv[1]:.5g}]'):<25}"
                     f"{start[i]:>10.5g}  {f'[{s.lo:g}, {s.hi:g}]':<16}"
                     f"{'yes' if rep['at_bound'][i] else 'no'}")
    lines.append(f"chi^2 {rep['chi2']:.4e}, reduced chi^2 {rep['redchi']:.4e} ({rep['dof']} "
                 f"degrees of freedom, {rep['n_residuals']} residuals); condition number "
                 f"{rep['condition_number']:.3g}")
    if rep.get("absolute_sigma"):
        lines.append(f"noise model: residuals in units of sigma; covariance x max(1, reduced "
                     f"chi^2) = {rep['covariance_scale']:.4g}")
    lines.append("correlation:")
    short = [n[:10] for n in rep["names"]]
    lines.append(" " * 24 + "".join(f"{n:>11}" for n in short))
    for n, row in zip(rep["names"], rep["correlation"], strict=True):
        lines.append(f"{n:<24}" + "".join(f"{c:>11.4f}" for c in row))
    lines.append("combinations the data determine (best first; 1-sigma width along each):")
    for c in rep["combinations"]:
        lines.append(f"  +-{c['std']:.3g}: {c['text']}")
    lines += [f"warning: {w}" for w in rep["warnings"]]
    return "\n".join(lines)


def provenance(argv: list[str], sets: list[str]) -> dict[str, Any]:
    """Command line (the explicit one that repeats the fit), every --set and the versions
    (python, jax, jaxlib, numpy, optax, rocksph_jax) and the XLA arithmetic
    (`rocksph_jax.sph.compile_options.describe`) for fit.json."""
    import platform

    import jax
    import jaxlib
    import optax

    import rocksph_jax
    from rocksph_jax.sph import compile_options

    return {"command_line": list(argv), "sets": list(sets),
            "versions": {"python": platform.python_version(), "jax": jax.__version__,
                         "jaxlib": jaxlib.__version__, "numpy": np.__version__,
                         "optax": optax.__version__, "rocksph_jax": rocksph_jax.__version__},
            "xla_math": compile_options.describe()}


def fitted_case(case: dict[str, Any], specs, values: np.ndarray, params) -> dict[str, Any]:
    """A copy of the resolved `case` with the fitted values written into their sections (user
    units; `params` the fitted Params, for derived keys): `rocksph run` of its TOML reproduces
    the fitted curve."""
    import copy

    out = copy.deepcopy(case)
    for s, v in zip(specs, values, strict=True):
        for key, val in transforms.case_entries(s, float(v), params).items():
            out[s.section][key] = val
    return out
