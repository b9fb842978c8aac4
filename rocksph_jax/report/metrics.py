"""Numbers a rock-mechanics user reads off a stress-strain curve (compression positive, MPa)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["curve_summary", "modulus_gpa"]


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
    before the peak, and (if given the strain where damage first appeared) the crack
    initiation stress (MPa) read off the curve at that strain."""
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
    if damage_onset_strain is not None and np.isfinite(damage_onset_strain):
        out["crack_initiation_stress_MPa"] = float(np.interp(damage_onset_strain, e, s))
        out["crack_initiation_strain"] = float(damage_onset_strain)
    return out
