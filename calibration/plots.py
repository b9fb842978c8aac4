"""Calibration figures: fitted vs measured curve, loss history, parameter traces, and the
sensitivity / correlation / Laplace-uncertainty panel.

matplotlib through `Figure` and the Agg canvas (no pyplot, no backend change); strain in %,
stress in MPa compression positive; files written atomically (temporary file + os.replace).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from rocksph_jax.report.figures import new_figure, save_figure

__all__ = ["plot_fit_curve", "plot_loss_history", "plot_parameter_traces", "plot_sensitivity",
           "plot_residuals", "plot_all"]


def _figure(w: float, h: float) -> Figure:
    return new_figure(w, h)


def _save(fig: Figure, path: str | os.PathLike, dpi: int = 130) -> Path:
    return save_figure(fig, path, dpi)


def plot_fit_curve(path: str | os.PathLike, measured: tuple[np.ndarray, np.ndarray],
                   curves: Sequence[tuple[np.ndarray, np.ndarray, str]],
                   stations: tuple[np.ndarray, np.ndarray] | None = None,
                   title: str | None = None) -> Path:
    """Measured curve (strain fraction, stress MPa) with simulated curves (strain, MPa, label)
    and the measured values at the stations (markers)."""
    fig = _figure(5.8, 4.2)
    ax = fig.add_subplot()
    e, s = measured
    ax.plot(np.asarray(e) * 100, s, "-", color="0.55", lw=2.5, label="measured")
    styles = ["--", "-", ":", "-."]
    for k, (ce, cs, label) in enumerate(curves):
        ax.plot(np.asarray(ce) * 100, cs, styles[k % 4], lw=1.4, label=label)
    if stations is not None:
        ax.plot(np.asarray(stations[0]) * 100, stations[1], "o", ms=3.5, mfc="none",
                color="k", label="stations (measured)")
    ax.set_xlabel("axial strain (%, compression +)")
    ax.set_ylabel("axial stress (MPa, compression +)")
    ax.set_xlim(left=0.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_loss_history(path: str | os.PathLike, loss: Sequence[float],
                      title: str = "loss history") -> Path:
    """Loss (dimensionless) per evaluated iterate, log scale."""
    fig = _figure(5.6, 3.8)
    ax = fig.add_subplot()
    val = np.asarray(loss, np.float64)
    ax.semilogy(np.arange(len(val)), np.maximum(val, 1e-300), "o-", ms=3)
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss (-)\nNRMSE$^2$ + peak, modulus terms")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_parameter_traces(path: str | os.PathLike, names: Sequence[str], units: Sequence[str],
                          values: Sequence[Sequence[float]],
                          reference: Mapping[str, float] | None = None) -> Path:
    """One panel per parameter: value (user unit) per iterate; `reference` drawn dashed."""
    v = np.asarray(values, np.float64).reshape(len(values), len(names))
    n = len(names)
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig = _figure(4.2 * cols, 2.6 * rows)
    for j, (name, unit) in enumerate(zip(names, units, strict=True)):
        ax = fig.add_subplot(rows, cols, j + 1)
        ax.plot(np.arange(len(v)), v[:, j], "o-", ms=3)
        if reference and name in reference:
            ax.axhline(reference[name], ls="--", color="tab:red", lw=1, label="reference")
            ax.legend(fontsize=7)
        ax.set_title(f"{name} ({unit})", fontsize=9)
        ax.set_xlabel("iteration", fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_sensitivity(path: str | os.PathLike, analysis: Mapping[str, Any]) -> Path:
    """Station sensitivities d stress / d ln x / peak, the parameter correlation matrix and the
    Laplace relative standard deviations (%)."""
    names = analysis["names"]
    e = np.asarray(analysis["station_strain"]) * 100
    sens = np.asarray(analysis["sensitivity"]).reshape(len(e), len(names))
    corr = np.asarray(analysis["correlation"])
    rel = np.asarray(analysis["laplace_rel_std"]) * 100
    fig = _figure(13.0, 3.9)
    ax = fig.add_subplot(1, 3, 1)
    order = np.argsort(e, kind="stable")
    for j, name in enumerate(names):
        ax.plot(e[order], sens[order, j], "o-", ms=2.5, lw=1, label=name)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("station strain (%)")
    ax.set_ylabel("d stress / d ln(x) / peak")
    ax.set_title("sensitivity", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    ax = fig.add_subplot(1, 3, 2)
    im = ax.imshow(corr, vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    for i in range(len(names)):
        for j in range(len(names)):
            ax.text(j, i, f"{corr[i, j]:.2f}", ha="center", va="center", fontsize=7)
    fig.colorbar(im, ax=ax, fraction=0.046)
    ax.set_title(f"correlation (condition {analysis['condition_number']:.3g})", fontsize=9)
    ax = fig.add_subplot(1, 3, 3)
    ax.bar(range(len(names)), np.clip(np.where(np.isfinite(rel), rel, 1e6), 1e-6, None),
           color="tab:blue")
    ax.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=7)
    ax.set_ylabel("Laplace std / value (%)")
    ax.set_yscale("log")
    ax.set_title("Laplace uncertainty", fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return _save(fig, path)


def plot_residuals(path: str | os.PathLike, strain: np.ndarray, measured_mpa: np.ndarray,
                   fitted_mpa: np.ndarray, title: str | None = None) -> Path:
    """Measured minus fitted stress (MPa) at the stations (strain fraction, shown in %)."""
    fig = _figure(6.0, 3.2)
    ax = fig.add_subplot(1, 1, 1)
    e = 100.0 * np.asarray(strain)
    res = np.asarray(measured_mpa) - np.asarray(fitted_mpa)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.plot(e, res, "o-", ms=3, lw=0.8, color="C3")
    ax.set_xlabel("axial strain (%)")
    ax.set_ylabel("measured - fitted (MPa)")
    ax.set_title(title or "residuals at the stations", fontsize=9)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_all(out_dir: str | os.PathLike, *, measured, curves, stations, history: Mapping,
             names: Sequence[str], units: Sequence[str], analysis: Mapping | None,
             reference: Mapping[str, float] | None = None, title: str | None = None
             ) -> list[Path]:
    """The four figures of a fit into `out_dir`: fit_curve.png, loss_history.png,
    parameter_traces.png, sensitivity.png (only with an analysis) and residuals.png (when
    `stations` also carries the fitted station stress)."""
    out = Path(out_dir)
    paths = [plot_fit_curve(out / "fit_curve.png", measured, curves, stations, title),
             plot_loss_history(out / "loss_history.png", history["loss"]),
             plot_parameter_traces(out / "parameter_traces.png", names, units,
                                   history["values"], reference)]
    if analysis is not None:
        paths.append(plot_sensitivity(out / "sensitivity.png", analysis))
    if len(stations) == 3:  # (strain, measured MPa, fitted MPa): the residual plot too
        paths.append(plot_residuals(out / "residuals.png", *stations))
    return paths
