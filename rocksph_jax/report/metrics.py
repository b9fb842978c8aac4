"""Numbers a rock-mechanics user reads off a stress-strain curve (compression positive, MPa)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["LAB_KEYS", "curve_summary", "first_failure", "lab_summary", "modulus_gpa",
           "run_summary", "volumetric_strain"]


def modulus_gpa(
    strain: np.ndarray, stress_mpa: np.ndarray, lo: float = 0.1, hi: float = 0.5
) -> float:
    """Pre-peak tangent modulus (GPa): least-squares slope between lo and hi x peak stress on
    the rising branch (before the peak)."""
    strain, stress_mpa = np.asarray(strain, float), np.asarray(stress_mpa, float)
    ipk = int(np.argmax(stress_mpa))
    peak = stress_mpa[ipk]
    sel = np.zeros(strain.shape, bool)
    sel[: ipk + 1] = True
    sel &= (stress_mpa >= lo * peak) & (stress_mpa <= hi * peak)
    if sel.sum() < 2:
        return float("nan")
    return float(np.polyfit(strain[sel], stress_mpa[sel], 1)[0] / 1e3)


def curve_summary(
    curve: Mapping[str, np.ndarray], *, damage_onset_strain: float | None = None
) -> dict[str, float]:
    """Peak stress (MPa), strain at peak, pre-peak modulus (GPa), residual stress at the end
    (MPa), stress drop after the peak (fraction of the peak), largest kinetic / external work
    before the peak, and the crack initiation stress (MPa) read off the curve at the strain
    where damage first appeared (`damage_onset_strain`, default: the curve's failure counts,
    `first_failure`)."""
    e = np.asarray(curve["axial_strain"], float)
    s = np.asarray(curve["axial_stress_MPa"], float)
    ipk = int(np.argmax(s))
    ke, w = np.asarray(curve["kinetic_energy"]), np.asarray(curve["external_work"])
    wsafe = np.where(w > 0, w, np.inf)
    settle = e >= 0.25 * e[ipk]  # skip the start-up ramp, where W ~ 0
    window = settle[: ipk + 1]
    ke_ratio = float(np.max((ke / wsafe)[: ipk + 1][window])) if window.any() else float("nan")
    out = {
        "peak_stress_MPa": float(s[ipk]),
        "peak_strain": float(e[ipk]),
        "modulus_GPa": modulus_gpa(e, s),
        "final_stress_MPa": float(s[-1]),
        "stress_drop_fraction": float((s[ipk] - s[ipk:].min()) / s[ipk]) if s[ipk] > 0 else 0.0,
        "max_ke_over_work_pre_peak": ke_ratio,
    }
    if damage_onset_strain is None and (ff := first_failure(curve)) is not None:
        damage_onset_strain = ff["strain"]
    if damage_onset_strain is not None and np.isfinite(damage_onset_strain):
        out["crack_initiation_stress_MPa"] = float(np.interp(damage_onset_strain, e, s))
        out["crack_initiation_strain"] = float(damage_onset_strain)
    return out


# --- UCS-test summary: what a rock-mechanics reader expects (ISRM suggested methods) ---------

LAB_KEYS: tuple[str, ...] = (
    "ucs_MPa", "strain_at_ucs", "tangent_modulus_50_GPa", "secant_modulus_50_GPa",
    "average_modulus_GPa", "lateral_ratio_50", "poisson_ratio_50", "crack_initiation_MPa",
    "crack_initiation_strain", "crack_damage_MPa", "crack_damage_strain",
    "residual_strength_MPa", "post_peak_modulus_GPa",
)


def _local_slope(x: np.ndarray, y: np.ndarray, sel: np.ndarray) -> float:
    return float(np.polyfit(x[sel], y[sel], 1)[0]) if sel.sum() >= 2 else float("nan")


def volumetric_strain(curve: Mapping[str, np.ndarray]) -> np.ndarray:
    """Plane-strain volumetric strain eps_v = eps_axial + eps_lateral (eps_zz = 0), compression
    positive like both strains: it grows while the specimen compacts and falls once cracks
    open (dilatancy)."""
    return np.asarray(curve["axial_strain"], float) + np.asarray(curve["lateral_strain"], float)


def first_failure(curve: Mapping[str, np.ndarray]) -> dict[str, float | str] | None:
    """The first recorded row with a failed particle (the curve's `tensile_failed` and
    `shear_failed` counts): its axial strain and stress (MPa) and the mode that failed first
    ("tensile", "shear" or "both" within one record interval); None if nothing failed or the
    curve has no counts (older run files: NaN)."""
    if "tensile_failed" not in curve or "shear_failed" not in curve:
        return None
    nt = np.nan_to_num(np.asarray(curve["tensile_failed"], float))
    ns = np.nan_to_num(np.asarray(curve["shear_failed"], float))
    hit = np.nonzero(nt + ns > 0)[0]
    if not hit.size:
        return None
    i = int(hit[0])
    mode = "both" if nt[i] > 0 and ns[i] > 0 else ("tensile" if nt[i] > 0 else "shear")
    return {"strain": float(curve["axial_strain"][i]),
            "stress_MPa": float(curve["axial_stress_MPa"][i]), "mode": mode}


def lab_summary(
    curve: Mapping[str, np.ndarray], *, first_failure_strain: float | None = None,
    band: tuple[float, float] = (0.4, 0.6),
) -> dict[str, float | None]:
    """The numbers of a UCS test report, from a compression-positive curve (MPa, fractions).

    - `ucs_MPa`, `strain_at_ucs`: the peak.
    - `tangent_modulus_50_GPa`: least-squares slope over the pre-peak stations between `band`
      x UCS (40-60 %); `secant_modulus_50_GPa`: 0.5 UCS over the strain where the rising branch
      first reaches it; `average_modulus_GPa`: slope over 10-50 % UCS (`modulus_gpa`).
    - `lateral_ratio_50`: -d eps_lateral / d eps_axial over the same band. In plane strain
      (eps_zz = 0) it is nu / (1 - nu), so `poisson_ratio_50` = ratio / (1 + ratio).
    - `crack_initiation_MPa` (sigma_ci): the stress at `first_failure_strain`, the strain at
      which the run's first particle failed (the simulation sees crack initiation directly);
      by default read from the curve's failure counts (`first_failure`, to one record
      interval); None when nothing failed.
    - `crack_damage_MPa` (sigma_cd): the stress at the volumetric strain reversal (the maximum
      of `volumetric_strain` on the pre-peak branch); None when eps_v still rises at the peak.
    - `residual_strength_MPa`: mean stress over the last 10 % of the strain range after the
      peak; `post_peak_modulus_GPa`: slope from the peak to where the stress first falls to
      half of it (negative), None if it never does.
    """
    e = np.asarray(curve["axial_strain"], float)
    s = np.asarray(curve["axial_stress_MPa"], float)
    lat = np.asarray(curve["lateral_strain"], float)
    if first_failure_strain is None and (ff := first_failure(curve)) is not None:
        first_failure_strain = ff["strain"]
    ipk = int(np.argmax(s))
    ucs = float(s[ipk])
    pre = np.arange(e.size) <= ipk
    mid = pre & (s >= band[0] * ucs) & (s <= band[1] * ucs)
    half = int(np.argmax(pre & (s >= 0.5 * ucs)))
    e_half = float(np.interp(0.5 * ucs, s[: half + 1], e[: half + 1])) if half > 0 else e[half]
    ratio = -_local_slope(e, lat, mid)
    ev = volumetric_strain(curve)
    icd = int(np.argmax(ev[: ipk + 1]))
    out: dict[str, float | None] = {
        "ucs_MPa": ucs,
        "strain_at_ucs": float(e[ipk]),
        "tangent_modulus_50_GPa": _local_slope(e, s, mid) / 1e3,
        "secant_modulus_50_GPa": 0.5 * ucs / e_half / 1e3 if e_half > 0 else float("nan"),
        "average_modulus_GPa": modulus_gpa(e, s),
        "lateral_ratio_50": ratio,
        "poisson_ratio_50": ratio / (1.0 + ratio),
        "crack_initiation_MPa": None, "crack_initiation_strain": None,
        "crack_damage_MPa": None, "crack_damage_strain": None,
        "residual_strength_MPa": None, "post_peak_modulus_GPa": None,
    }
    if first_failure_strain is not None and e[0] <= first_failure_strain <= e[-1]:
        out["crack_initiation_strain"] = float(first_failure_strain)
        out["crack_initiation_MPa"] = float(np.interp(first_failure_strain, e, s))
    if icd < ipk:
        out["crack_damage_MPa"], out["crack_damage_strain"] = float(s[icd]), float(e[icd])
    post = np.arange(e.size) > ipk
    if post.any():
        tail = post & (e >= e[-1] - 0.1 * (e[-1] - e[0]))
        out["residual_strength_MPa"] = float(np.mean(s[tail])) if tail.any() else float(s[-1])
        drop = np.nonzero(post & (s <= 0.5 * ucs))[0]
        if drop.size:
            j = int(drop[0])
            out["post_peak_modulus_GPa"] = float((s[j] - ucs) / (e[j] - e[ipk]) / 1e3)
    return out


QUASI_STATIC_KE_FRACTION = 0.02  # docs/rate.md: above it the peak rises with the platen speed


def run_summary(curve: Mapping[str, np.ndarray],
                snapshots: Sequence[Mapping[str, Any]] = ()) -> dict[str, Any]:
    """Everything `summary.json` holds: `lab_summary` (UCS-test numbers), `curve_summary`'s
    extra checks, `quasi_static` (the kinetic energy stayed within QUASI_STATIC_KE_FRACTION of
    the platens' work before the peak), and the first failure: strain, stress and mode from
    the curve's counts (to one record interval); `first_failure_where_mm`, the centroid (x, y
    in mm) and count of the failed particles in the first snapshot that has any (to one
    snapshot interval)."""
    out: dict[str, Any] = dict(lab_summary(curve))
    extra = curve_summary(curve)
    for k in ("modulus_GPa", "final_stress_MPa", "stress_drop_fraction",
              "max_ke_over_work_pre_peak"):
        out[k] = extra[k]
    ke = extra["max_ke_over_work_pre_peak"]
    out["quasi_static"] = bool(ke <= QUASI_STATIC_KE_FRACTION) if np.isfinite(ke) else None
    ff = first_failure(curve)
    out["first_failure_mode"] = None if ff is None else ff["mode"]
    out["first_failure_where_mm"] = None
    for sn in snapshots:
        failed = np.asarray(sn["fail_mode"]) > 0
        if failed.any():
            xy = np.asarray(sn["positions"], float)[failed].mean(axis=0) * 1e3
            out["first_failure_where_mm"] = {"x": float(xy[0]), "y": float(xy[1]),
                                             "n_failed": int(failed.sum()),
                                             "snapshot_step": int(sn["step"])}
            break
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
            for k, v in out.items()}
