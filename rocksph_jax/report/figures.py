"""Figures from recorded runs: stress-strain curve, particle fields, Table-2 panels, animation.

Host-side matplotlib only, through `matplotlib.figure.Figure` and the Agg canvas: no pyplot, no
global backend change, never a window. Inputs follow the contract in `rocksph_jax.io` (curve
and snapshot dicts, SI units, stress tension positive). Figures show the rock-mechanics view:
coordinates in mm, strain in %, stress in MPa *compression positive*. Every file is written
atomically (temporary file + `os.replace`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from rocksph_jax.io import atomic_path

__all__ = [
    "FIELDS", "failure_index", "estimate_dx", "plot_curve", "plot_diagnostics",
    "plot_particles", "plot_table2", "animate_cracks", "plot_run", "plot_lab",
]

INTACT_RGB = np.array([0.86, 0.86, 0.86])
TENSILE_RGB = np.array([0.84, 0.15, 0.16])
SHEAR_RGB = np.array([0.12, 0.35, 0.78])


def failure_index(snapshot: Mapping[str, Any]) -> np.ndarray:
    """Diagnostic D_fa = min(1, eps_p / max(eps_p) + D): plastic strain scaled to its maximum
    plus damage, the paper's failure-area measure (pictures only)."""
    eps_p = np.asarray(snapshot["plastic_strain"], dtype=np.float64)
    d = np.asarray(snapshot["damage"], dtype=np.float64)
    peak = float(eps_p.max()) if eps_p.size else 0.0
    scaled = eps_p / peak if peak > 0 else np.zeros_like(eps_p)
    return np.clip(scaled + d, 0.0, 1.0)


def _stress_mpa_comp(snapshot: Mapping[str, Any]) -> np.ndarray:
    """(N, 4) stress in MPa, compression positive (xx, yy, xy, zz)."""
    return -np.asarray(snapshot["stress"], dtype=np.float64) / 1e6


def _von_mises_mpa(snapshot: Mapping[str, Any]) -> np.ndarray:
    xx, yy, xy, zz = _stress_mpa_comp(snapshot).T
    m = (xx + yy + zz) / 3.0
    return np.sqrt(1.5 * ((xx - m) ** 2 + (yy - m) ** 2 + (zz - m) ** 2) + 3.0 * xy**2)


def _disp_mm(snapshot: Mapping[str, Any]) -> np.ndarray:
    return np.asarray(snapshot["displacement"], dtype=np.float64) * 1e3


# field -> (values(snapshot), colourbar label with unit, colormap, fixed (vmin, vmax) or None)
FIELDS: dict[str, tuple[Any, str, str, tuple[float, float] | None]] = {
    "damage": (lambda s: np.asarray(s["damage"], float), "damage D (-)", "magma_r", (0.0, 1.0)),
    "failure_index": (failure_index, "failure index D_fa (-)", "magma_r", (0.0, 1.0)),
    "plastic_strain": (lambda s: np.asarray(s["plastic_strain"], float),
                       "accumulated plastic strain (-)", "viridis", None),
    "displacement": (lambda s: np.linalg.norm(_disp_mm(s), axis=1),
                     "displacement |u| (mm)", "viridis", None),
    "displacement_x": (lambda s: _disp_mm(s)[:, 0], "u_x (mm, right positive)", "coolwarm", None),
    "displacement_y": (lambda s: _disp_mm(s)[:, 1], "u_y (mm, up positive)", "coolwarm", None),
    "stress_xx": (lambda s: _stress_mpa_comp(s)[:, 0], "sigma_xx (MPa, compression +)", "turbo",
                  None),
    "stress_yy": (lambda s: _stress_mpa_comp(s)[:, 1], "sigma_yy (MPa, compression +)", "turbo",
                  None),
    "stress_xy": (lambda s: _stress_mpa_comp(s)[:, 2], "sigma_xy (MPa, sign of -sigma)",
                  "coolwarm", None),
    "stress_zz": (lambda s: _stress_mpa_comp(s)[:, 3], "sigma_zz (MPa, compression +)", "turbo",
                  None),
    "mean_stress": (lambda s: _stress_mpa_comp(s)[:, [0, 1, 3]].mean(axis=1),
                    "mean stress p (MPa, compression +)", "turbo", None),
    "von_mises": (_von_mises_mpa, "von Mises stress (MPa)", "turbo", None),
}
_ALLOWED = ["fail_mode", *FIELDS]


def estimate_dx(snapshot: Mapping[str, Any]) -> float:
    """Particle spacing (m): lattice spacing of the reference positions, else sqrt(area / N)."""
    pos = np.asarray(snapshot["positions"], dtype=np.float64)
    x0 = pos - np.asarray(snapshot["displacement"], dtype=np.float64)
    n = max(len(pos), 1)
    span = np.ptp(x0, axis=0) if len(pos) else np.zeros(2)
    dx_area = math.sqrt(max(float(span[0] * span[1]), 1e-30) / n)
    # distinct lattice columns (x equal to 1e-3 dx_area), one actual x per column, sorted
    _, first = np.unique(np.round(x0[:, 0] / max(dx_area, 1e-30) * 1e3), return_index=True)
    steps = np.diff(x0[first, 0])
    if steps.size:
        dx_lat = float(np.median(steps))
        if 0.5 * dx_area <= dx_lat <= 2.0 * dx_area:
            return dx_lat
    return dx_area


def _limits_mm(positions: Sequence[np.ndarray], dx_mm: float) -> tuple[tuple, tuple]:
    allp = np.concatenate([np.asarray(p, dtype=np.float64) * 1e3 for p in positions])
    lo, hi = allp.min(axis=0) - dx_mm, allp.max(axis=0) + dx_mm
    return (lo[0], hi[0]), (lo[1], hi[1])


def _mode_colors(snapshot: Mapping[str, Any]) -> np.ndarray:
    """Intact light grey (darker where damaged); tensile red, shear blue, shaded by D_fa."""
    mode = np.asarray(snapshot["fail_mode"]).astype(int)
    d = np.clip(np.asarray(snapshot["damage"], dtype=np.float64), 0.0, 1.0)
    s = (0.35 + 0.65 * failure_index(snapshot))[:, None]
    rgb = np.where((mode == 0)[:, None], INTACT_RGB * (1.0 - 0.45 * d[:, None]), 0.0)
    for k, col in ((1, TENSILE_RGB), (2, SHEAR_RGB)):
        rgb = np.where((mode == k)[:, None], INTACT_RGB * (1.0 - s) + col * s, rgb)
    return rgb


def _draw_field(
    fig: Figure, ax: Any, snapshot: Mapping[str, Any], field: str, dx_m: float | None,
    limits: tuple[tuple, tuple] | None = None, colorbar: bool = True,
) -> None:
    """Scatter the particles of `snapshot` on `ax` coloured by `field` (squares of side dx)."""
    if field not in _ALLOWED:
        raise ValueError(f"field = {field!r} is not known: allowed {_ALLOWED}")
    dx_m = float(dx_m) if dx_m is not None else estimate_dx(snapshot)
    if not dx_m > 0:
        raise ValueError(f"dx_m = {dx_m!r} is out of range: allowed > 0 (m)")
    xy = np.asarray(snapshot["positions"], dtype=np.float64) * 1e3
    if field == "fail_mode":
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=_mode_colors(snapshot), marker="s", linewidths=0)
        mode = np.asarray(snapshot["fail_mode"]).astype(int)
        handles = [Patch(color=c, label=f"{lab} ({int((mode == k).sum())})") for k, lab, c in
                   ((0, "intact", INTACT_RGB), (1, "tensile", TENSILE_RGB),
                    (2, "shear", SHEAR_RGB))]
        ax.legend(handles=handles, loc="upper right", fontsize=7, framealpha=0.8)
    else:
        fn, label, cmap, rng = FIELDS[field]
        vals = fn(snapshot)
        vmin, vmax = rng if rng is not None else (None, None)
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=vals, cmap=cmap, vmin=vmin, vmax=vmax,
                        marker="s", linewidths=0)
        if colorbar:
            fig.colorbar(sc, ax=ax, label=label, shrink=0.85)
    xlim, ylim = limits if limits is not None else _limits_mm([xy / 1e3], dx_m * 1e3)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    # Marker side = dx on screen: points per mm from the (final) axes box under equal aspect.
    box = ax.get_position()
    w_in, h_in = box.width * fig.get_figwidth(), box.height * fig.get_figheight()
    in_per_mm = min(w_in / (xlim[1] - xlim[0]), h_in / (ylim[1] - ylim[0]))
    sc.set_sizes([max((1.06 * dx_m * 1e3 * in_per_mm * 72.0) ** 2, 0.05)])  # 6 % overlap: no seams


def _new_figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | os.PathLike, dpi: int = 150) -> Path:
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=dpi)
    return path


# public names for other packages' figures (calibration/plots.py)
new_figure = _new_figure
save_figure = _save


def _title(snapshot: Mapping[str, Any], curve: Mapping[str, Any] | None = None) -> str:
    """Where on the curve a snapshot was taken: axial strain (%) and stress (MPa), read from
    the run's `curve` at the snapshot's time (the step alone when no curve is given)."""
    step = f"step {int(snapshot['step'])}"
    if curve is None or not len(np.atleast_1d(curve.get("time_s", []))):
        return step
    t = np.asarray(curve["time_s"], float)
    at = float(snapshot["time_s"])
    strain = float(np.interp(at, t, np.asarray(curve["axial_strain"], float))) * 100.0
    stress = float(np.interp(at, t, np.asarray(curve["axial_stress_MPa"], float)))
    return f"axial strain {strain:.3g} %, axial stress {stress:.3g} MPa ({step})"


def _short_title(snapshot: Mapping[str, Any], curve: Mapping[str, Any] | None) -> str:
    """Two short lines for a frame of a contact sheet: strain (%) and stress (MPa)."""
    long = _title(snapshot, curve)
    if not long.startswith("axial strain"):
        return long
    strain, stress = long.split(" (step")[0].split(", ")
    return f"{strain.replace('axial strain ', '')}\n{stress.replace('axial stress ', '')}"


def _field_name(field: str) -> str:
    """A field's name for a title: 'damage by mechanism', or its colourbar label sans unit."""
    if field == "fail_mode":
        return "damage by mechanism"
    return FIELDS[field][1].split(" (")[0]


# ----------------------------------------------------------------------------- figures
def plot_curve(
    curve: Mapping[str, Any], path: str | os.PathLike,
    experimental: tuple[np.ndarray, np.ndarray] | Mapping[str, Any] | None = None,
    title: str | None = None,
) -> Path:
    """Axial stress (MPa) against axial strain (%), both compression positive; peak marked.

    `experimental`: (strain fraction, stress MPa), e.g. from `read_experimental_curve`, or a
    dict with `axial_strain` and `axial_stress_MPa`; drawn as markers over the simulation.
    """
    strain = np.asarray(curve["axial_strain"], dtype=np.float64) * 100.0
    stress = np.asarray(curve["axial_stress_MPa"], dtype=np.float64)
    fig = _new_figure(5.5, 4.2)
    ax = fig.add_subplot()
    ax.plot(strain, stress, "-", color="k", lw=1.5, label="SPH")
    if stress.size and np.isfinite(stress).any():
        i = int(np.nanargmax(stress))
        ax.plot(strain[i], stress[i], "o", color="tab:red", ms=5,
                label=f"peak {stress[i]:.3g} MPa at {strain[i]:.3g} %")
    if experimental is not None:
        if isinstance(experimental, Mapping):
            es, ep = experimental["axial_strain"], experimental["axial_stress_MPa"]
        else:
            es, ep = experimental
        ax.plot(np.asarray(es, float) * 100.0, np.asarray(ep, float), "o", ms=3, mfc="none",
                color="tab:blue", label="experiment")
    ax.set_xlabel("axial strain (%, compression +)")
    ax.set_ylabel("axial stress (MPa, compression +)")
    ax.set_xlim(left=0.0)
    ax.set_ylim(bottom=min(0.0, float(np.nanmin(stress))) if stress.size else 0.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_diagnostics(curve: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Equilibrium and quasi-static checks: top and bottom platen forces (kN/m) and kinetic
    energy / external work against time (ms)."""
    t = np.asarray(curve["time_s"], dtype=np.float64) * 1e3
    fig = _new_figure(9.0, 3.6)
    a1, a2 = fig.subplots(1, 2)
    a1.plot(t, np.asarray(curve["top_force_N_per_m"], float) / 1e3, label="top")
    a1.plot(t, np.asarray(curve["bottom_force_N_per_m"], float) / 1e3, "--", label="bottom")
    a1.set_xlabel("time (ms)")
    a1.set_ylabel("platen force (kN/m, compression +)")
    a1.legend(fontsize=8)
    ke = np.asarray(curve["kinetic_energy"], dtype=np.float64)
    w = np.asarray(curve["external_work"], dtype=np.float64)
    ratio = np.where(w > 0, ke / np.where(w > 0, w, 1.0), np.nan)
    a2.plot(t, ratio, color="tab:purple")
    if np.isfinite(ratio).any() and np.nanmax(ratio) > 0:
        a2.set_yscale("log")
    a2.set_xlabel("time (ms)")
    a2.set_ylabel("kinetic energy / external work (-)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_particles(
    snapshot: Mapping[str, Any], path: str | os.PathLike, field: str = "damage",
    dx_m: float | None = None, title: str | None = None,
    curve: Mapping[str, Any] | None = None,
) -> Path:
    """Particles coloured by `field` (see `FIELDS`, or 'fail_mode' for the damage map coloured
    by mechanism: intact grey, tensile red, shear blue), mm axes, colourbar with units.
    `dx_m`: particle spacing (m) for the marker size; estimated from the snapshot if None.
    `curve`: the run's curve, to title the snapshot with its axial strain and stress."""
    if field not in _ALLOWED:
        raise ValueError(f"field = {field!r} is not known: allowed {_ALLOWED}")
    fig = _new_figure(4.6, 6.4)
    ax = fig.add_subplot()
    fig.subplots_adjust(left=0.14, right=0.92, bottom=0.08, top=0.93)
    _draw_field(fig, ax, snapshot, field, dx_m)
    ax.set_title(title or f"{_field_name(field)}\n{_title(snapshot, curve)}", fontsize=9)
    return _save(fig, path)


def plot_table2(
    snapshot: Mapping[str, Any], path: str | os.PathLike, dx_m: float | None = None,
    curve: Mapping[str, Any] | None = None,
) -> Path:
    """Three panels as in the paper's Table 2: damage by mechanism, displacement magnitude (mm),
    vertical stress sigma_yy (MPa, compression positive); titled with the snapshot's axial
    strain and stress when the run's `curve` is given."""
    fig = _new_figure(13.0, 5.8)
    axes = fig.subplots(1, 3)
    fig.subplots_adjust(left=0.05, right=0.97, bottom=0.09, top=0.9, wspace=0.45)
    for ax, field, name in zip(axes, ("fail_mode", "displacement", "stress_yy"),
                               ("damage by mechanism", "displacement", "vertical stress"),
                               strict=True):
        _draw_field(fig, ax, snapshot, field, dx_m)
        ax.set_title(name, fontsize=10)
    fig.suptitle(_title(snapshot, curve), fontsize=10)
    return _save(fig, path)


def animate_cracks(
    snapshots: Sequence[Mapping[str, Any]], path: str | os.PathLike, field: str = "fail_mode",
    fps: float = 4.0, max_frames: int = 30, dx_m: float | None = None,
    curve: Mapping[str, Any] | None = None,
) -> Path:
    """Crack growth: GIF if `path` ends in .gif (Pillow), else a PNG contact sheet of frames.

    At most `max_frames` frames, evenly spaced and always including the last; fixed axes.
    Returns the path written (a .gif request falls back to .png if Pillow is missing).
    `curve`: the run's curve, so that each frame is titled with its axial strain and stress.
    """
    if not snapshots:
        raise ValueError("snapshots: empty list; animate_cracks needs at least one snapshot")
    if max_frames < 1 or not fps > 0:
        raise ValueError(f"max_frames = {max_frames} (allowed >= 1), fps = {fps} (allowed > 0)")
    idx = np.unique(np.linspace(0, len(snapshots) - 1, min(max_frames, len(snapshots))).round())
    frames = [snapshots[int(i)] for i in idx]
    dx = float(dx_m) if dx_m is not None else estimate_dx(frames[-1])
    limits = _limits_mm([f["positions"] for f in frames], dx * 1e3)
    path = Path(path)
    if path.suffix.lower() == ".gif":
        try:
            from PIL import Image
        except ImportError:
            path = path.with_suffix(".png")
        else:
            images = []
            for snap in frames:
                fig = _new_figure(3.2, 5.0)
                ax = fig.add_subplot()
                fig.subplots_adjust(left=0.18, right=0.95, bottom=0.09, top=0.93)
                _draw_field(fig, ax, snap, field, dx, limits, colorbar=False)
                ax.set_title(_title(snap, curve).replace(" (step", "\n(step"), fontsize=7)
                fig.canvas.draw()
                rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
                images.append(Image.fromarray(rgb).convert("P", palette=Image.Palette.ADAPTIVE))
            with atomic_path(path) as tmp:
                images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                               duration=int(1000 / fps), loop=0)
            return path
    ncol = min(len(frames), 6)
    nrow = math.ceil(len(frames) / ncol)
    fig = _new_figure(2.0 * ncol, 3.3 * nrow)
    axes = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    fig.subplots_adjust(left=0.04, right=0.99, bottom=0.04, top=0.95, wspace=0.3, hspace=0.35)
    for ax, snap in zip(axes, frames, strict=False):
        _draw_field(fig, ax, snap, field, dx, limits, colorbar=False)
        ax.set_title(_short_title(snap, curve), fontsize=7)
        ax.tick_params(labelsize=6)
    for ax in axes[len(frames):]:
        ax.set_axis_off()
    return _save(fig, path, dpi=100)


def plot_run(
    run: Mapping[str, Any], out_dir: str | os.PathLike,
    experimental: tuple[np.ndarray, np.ndarray] | None = None,
) -> list[Path]:
    """Redraw every figure of a `read_run` result into `out_dir`; returns the paths.

    stress_strain.png, quasi_static.png, ucs_test.png (`plot_lab`), and for the last snapshot
    damage_by_mode.png, damage.png, von_mises.png, table2.png; crack_growth.gif when there are
    >= 2 snapshots. Title from `case['meta']['name']`, particle spacing from
    `case['specimen']['dx_mm']` when present (else estimated from the particles).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    curve, snaps = run["curve"], list(run["snapshots"])
    case = run.get("meta", {}).get("case", {}) or {}
    name = case.get("meta", {}).get("name") or case.get("name")
    dx_mm = case.get("specimen", {}).get("dx_mm")
    if len(curve["axial_strain"]):
        written.append(plot_curve(curve, out / "stress_strain.png", experimental,
                                  title=str(name) if name else None))
        written.append(plot_diagnostics(curve, out / "quasi_static.png"))
        written.append(plot_lab(curve, out / "ucs_test.png", title=str(name) if name else None))
    if snaps:
        last = snaps[-1]
        dx = float(dx_mm) * 1e-3 if dx_mm else estimate_dx(snaps[0])
        for field, fname in (("fail_mode", "damage_by_mode"), ("damage", "damage"),
                             ("von_mises", "von_mises")):
            written.append(plot_particles(last, out / f"{fname}.png", field, dx, curve=curve))
        written.append(plot_table2(last, out / "table2.png", dx, curve=curve))
        if len(snaps) >= 2:
            written.append(animate_cracks(snaps, out / "crack_growth.gif", dx_m=dx,
                                          curve=curve))
    return written


def plot_lab(curve: Mapping[str, Any], path: str | os.PathLike,
             summary: Mapping[str, Any] | None = None, title: str | None = None) -> Path:
    """The UCS-test figure of a lab report: axial stress (MPa) against axial, lateral and
    volumetric strain (%, compression positive; lateral widening negative), with the crack
    initiation (sigma_ci), crack damage (sigma_cd) and peak (UCS) stresses marked.
    `summary`: `analysis.lab_summary` of the curve (computed here when None)."""
    from rocksph_jax.report import metrics as analysis

    s = analysis.lab_summary(curve) if summary is None else summary
    stress = np.asarray(curve["axial_stress_MPa"], float)
    strains = {"axial": np.asarray(curve["axial_strain"], float) * 100.0,
               "lateral": np.asarray(curve["lateral_strain"], float) * 100.0,
               "volumetric": analysis.volumetric_strain(curve) * 100.0}
    fig = _new_figure(7.6, 4.5)
    ax = fig.add_subplot()
    for (name, e), color in zip(strains.items(), ("k", "tab:blue", "tab:green"), strict=True):
        ax.plot(e, stress, "-", color=color, lw=1.4, label=f"{name} strain")
    marks = (("UCS", s.get("ucs_MPa"), "tab:red"),
             ("$\\sigma_{cd}$", s.get("crack_damage_MPa"), "tab:purple"),
             ("$\\sigma_{ci}$", s.get("crack_initiation_MPa"), "tab:orange"))
    for label, value, color in marks:
        if value is not None and np.isfinite(value):
            ax.axhline(value, color=color, lw=0.8, ls="--",
                       label=f"{label} = {value:.3g} MPa")
    ax.axvline(0.0, color="0.5", lw=0.6)
    ax.set_xlabel("strain (%, compression +)")
    ax.set_ylabel("axial stress (MPa, compression +)")
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # off the curves
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)
