"""Jacobian-based analysis of a fit: sensitivity, identifiability, Laplace uncertainty; and the
gradient norm along a run.

At the fitted point z* the residual Jacobian J (M, P) is taken per *user unit* of each parameter
(latent Jacobian / (dx/dz)). With the loss L = |r|^2 read as a Gaussian negative log-likelihood
with unknown common variance (r_i ~ N(0, s^2), s^2 = L / (M - P)), the Laplace (Gauss-Newton)
posterior covariance is C = s^2 (J^T J)^-1. Reported: standard deviations sqrt(diag C), the
correlation matrix, the singular values of the column-scaled Jacobian J diag(|x|) and their
condition number (a tiny singular value = a parameter combination the curve cannot see), and the
normalised station sensitivities d stress / d ln x / peak stress. C is computed with a
pseudo-inverse, so an unidentifiable direction shows up as a huge standard deviation, not a crash.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from calibration import curves, fit, transforms
from rocksph_jax.sph.state import Model, Params, State

__all__ = ["analyse", "gradient_norm_history", "FOUR_FIELDS"]

FOUR_FIELDS = ("cohesion_pa", "softening_threshold", "weibull_log10_k", "weibull_m")


def analyse(problem: fit.Problem | fit.JointProblem, z: np.ndarray,
            mode: fit.Mode | None = None) -> dict[str, Any]:
    """Sensitivity, correlation and Laplace standard deviations at latent z (JSON-ready)."""
    z = np.asarray(z, np.float64)
    r, Jr, _, Js = problem.outputs_jacobian(z, mode)
    specs = problem.specs
    x = problem.values(z)
    slope = transforms.latent_slope(specs, z)
    Jr_u, Js_u = Jr / slope, Js / slope
    p = Jr_u.shape[1]
    loss = float(r @ r)
    m = int(np.count_nonzero(np.any(Jr != 0, axis=1) | (r != 0)))  # zero-weight rows: no data
    dof = max(m - p, 1)
    s2 = loss / dof
    scale = np.where(x != 0, np.abs(x), 1.0)
    Js_scaled = Jr_u * scale  # per relative change of each parameter
    H = Js_scaled.T @ Js_scaled
    hinv = np.linalg.pinv(H, rcond=1e-13, hermitian=True)
    cov = s2 * hinv * np.outer(scale, scale)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    dh = np.sqrt(np.maximum(np.diag(hinv), 1e-300))  # correlations do not depend on s^2
    corr = np.clip(hinv / np.outer(dh, dh), -1.0, 1.0)
    sv = np.linalg.svd(Js_scaled, compute_uv=False)
    sens, strains = [], []
    row = 0
    for part in problem.problems:
        n = part.stations.n
        peak = float(part.target.peak)
        sens.append(Js_u[row:row + n] * x / peak)
        strains.append(part.stations.strain)
        row += n
    sens_all = np.concatenate(sens)
    return {
        "names": list(problem.names),
        "units": [s.unit for s in specs],
        "values": x.tolist(),
        "loss": loss,
        "n_residuals": m,
        "residual_variance": s2,
        "laplace_std": std.tolist(),
        "laplace_rel_std": (std / scale).tolist(),
        "covariance": cov.tolist(),
        "correlation": corr.tolist(),
        "singular_values": sv.tolist(),
        "condition_number": float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf"),
        "station_strain": np.concatenate(strains).tolist(),
        "sensitivity": sens_all.tolist(),
        "sensitivity_rms": np.sqrt(np.mean(sens_all**2, axis=0)).tolist(),
        "note": "sensitivity = d stress / d ln(parameter) / peak stress at each station; "
                "Laplace covariance = s^2 (J^T J)^-1 with s^2 = loss / (n_residuals - n_params)",
    }


def gradient_norm_history(model: Model, params: Params, state: State, n_steps: int,
                          fields: Sequence[str] = FOUR_FIELDS,
                          mode: fit.Mode = "forward") -> dict[str, Any]:
    """d stress / d ln(theta) (MPa) at every record of a run, for the Params `fields`.

    Returns the record strains, stresses (MPa), the (R, P) relative Jacobian, its row norm
    (MPa per unit relative change, all fields together) and a summary: peak record, largest
    norm before and after the peak and their ratio (does the gradient explode after the peak?).
    """
    rec = curves.record_strains(model, params, n_steps)
    stations = curves.make_stations(rec, rec)
    y, J = fit.curve_jacobian(model, params, state, n_steps, stations, fields, mode)
    theta = np.asarray([float(getattr(params, f)) for f in fields])
    rel = J * theta / 1e6
    norm = np.linalg.norm(rel, axis=1)
    stress = y / 1e6
    k = int(np.argmax(stress))
    pre = float(np.max(norm[: k + 1]))
    post = float(np.max(norm[k + 1:])) if k + 1 < len(norm) else float("nan")
    return {
        "fields": list(fields),
        "strain": rec.tolist(),
        "stress_MPa": stress.tolist(),
        "jacobian_rel_MPa": rel.tolist(),
        "norm_MPa": norm.tolist(),
        "peak_index": k,
        "peak_stress_MPa": float(stress[k]),
        "max_norm_pre_peak_MPa": pre,
        "max_norm_post_peak_MPa": post,
        "post_over_pre": post / pre if pre > 0 else float("inf"),
        "finite": bool(np.all(np.isfinite(J))),
    }
