"""A study's figures: every curve overlaid, the trend of strength and stiffness against one
sweep key, and the final damage maps of every point. Matplotlib without pyplot."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from rocksph_jax import io
from rocksph_jax.studies.spec import Study, _label_value

__all__ = ["plot_curves", "plot_trend", "plot_damage_maps"]

def _num(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path, dpi: int = 110) -> Path:
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return Path(path)


def _key_label(key: str) -> str:
    leaf = key.split(".")[-1]
    for unit, text in (("_mm", " (mm)"), ("_MPa", " (MPa)"), ("_GPa", " (GPa)"),
                       ("_deg", " (deg)"), ("_m_s", " (m/s)")):
        if leaf.endswith(unit):
            return key[: len(key) - len(unit)] + text
    return key


def _point_label(key: str, value: Any) -> str:
    """'specimen.flaws.0.angle_deg', 30.0 -> 'angle = 30 deg' (legend of a study point)."""
    name = _key_label(key.split(".")[-1])
    text = f"{value:g}" if isinstance(value, float) else str(value)
    if name.endswith(")") and " (" in name:
        name, unit = name[:-1].split(" (")
        return f"{name} = {text} {unit}"
    return f"{name} = {text}"


def plot_curves(study: Study, rows, curves: Mapping[str, Mapping[str, np.ndarray]],
                path: str | Path) -> Path:
    """Every point's stress-strain curve overlaid (strain %, stress MPa, compression +)."""
    fig = _figure(8.2, 4.4)
    ax = fig.add_subplot()
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    n = max(len(rows) - 1, 1)
    for k, r in enumerate(rows):
        c = curves.get(r["point"])
        if c is None:
            continue
        label = ", ".join(_point_label(kk, r[kk]) for kk in study.keys)
        ax.plot(100 * c["axial_strain"], c["axial_stress_MPa"], color=cmap(0.9 * k / n), lw=1.2,
                label=label)
    ax.set_xlabel("axial strain (%, compression +)")
    ax.set_ylabel("axial stress (MPa, compression +)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    # beside the axes, never over the peaks
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0),
              ncol=1 if len(rows) <= 16 else 2)
    ax.set_title(f"study {study.name}: stress-strain curves", fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(path))


def plot_trend(study: Study, rows, path: str | Path) -> Path:
    """Peak strength and crack initiation stress (left) and pre-peak modulus (right) against
    the trend key; one line per combination of the other sweep keys."""
    x_key = study.trend
    others = [k for k in study.keys if k != x_key]
    xs = [r[x_key] for r in rows]
    numeric = all(isinstance(x, int | float) and not isinstance(x, bool) for x in xs)
    cats = list(dict.fromkeys(str(x) for x in xs))
    xpos = (lambda v: float(v)) if numeric else (lambda v: float(cats.index(str(v))))
    series: dict[tuple, list] = {}
    for r in rows:
        series.setdefault(tuple(r[k] for k in others), []).append(r)
    fig = _figure(9.0, 3.8)
    a1, a2 = fig.subplots(1, 2)
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    for j, (key, rs) in enumerate(series.items()):
        rs = sorted(rs, key=lambda r: xpos(r[x_key]))
        x = [xpos(r[x_key]) for r in rs]
        lab = ", ".join(f"{k.split('.')[-1]} {v}" for k, v in zip(others, key, strict=True))
        col = cmap(j % 10)
        a1.plot(x, [_num(r["peak_stress_MPa"]) for r in rs], "o-", color=col,
                label=("peak " + lab).strip())
        a1.plot(x, [_num(r["crack_initiation_stress_MPa"]) for r in rs], "x--", color=col,
                label=("crack initiation " + lab).strip())
        a2.plot(x, [_num(r["modulus_GPa"]) for r in rs], "s-", color=col,
                label=("own window " + lab).strip())
        if any(math.isfinite(_num(r.get("modulus_common_GPa"))) for r in rs):
            a2.plot(x, [_num(r.get("modulus_common_GPa")) for r in rs], "^:", color=col,
                    label=("common window " + lab).strip())
    for a in (a1, a2):
        a.set_xlabel(_key_label(x_key))
        a.grid(alpha=0.3)
        if not numeric:
            a.set_xticks(range(len(cats)), cats, rotation=20, fontsize=7)
    a1.set_ylabel("stress (MPa, compression +)")
    a1.set_ylim(bottom=0)
    a2.set_ylabel("pre-peak modulus (GPa)")
    mods = [_num(r.get(k)) for r in rows for k in ("modulus_GPa", "modulus_common_GPa")]
    mods = [m for m in mods if math.isfinite(m)]
    if mods:  # at least +-5 % around the mean: round-off spread is not drawn as a trend
        mid, half = 0.5 * (max(mods) + min(mods)), 0.5 * (max(mods) - min(mods))
        half = max(half * 1.15, 0.05 * mid)
        a2.set_ylim(mid - half, mid + half)
    a1.legend(fontsize=7, loc="best")
    a2.legend(fontsize=7, loc="best")
    a1.set_title(f"study {study.name}: strength", fontsize=10)
    a2.set_title("stiffness", fontsize=10)
    fig.tight_layout()
    return _save(fig, Path(path))


def plot_damage_maps(study: Study, rows, out_dir: str | Path, path: str | Path) -> Path | None:
    """The final particles of every point coloured by failure mechanism (intact grey, tensile
    red, shear blue), one panel per point: for a two-key grid, rows = first key, columns =
    second key (the layout of the paper's Tables 4-7); else one row (wrapping after 6)."""
    from rocksph_jax.report.figures import INTACT_RGB, SHEAR_RGB, TENSILE_RGB

    out_dir = Path(out_dir)
    snaps = {}
    for r in rows:
        f = out_dir / "runs" / r["point"] / "run.h5"
        if f.is_file():
            run = io.read_run(f)
            if run["snapshots"]:
                snaps[r["point"]] = (run["snapshots"][-1], run["meta"]["case"])
    if not snaps:
        return None
    keys = study.keys
    if study.mode == "grid" and len(keys) == 2:
        k0, k1 = keys
        v0, v1 = study.sweep[k0], study.sweep[k1]
        place = {r["point"]: (v0.index(r[k0]) if r[k0] in v0 else 0,
                              v1.index(r[k1]) if r[k1] in v1 else 0) for r in rows}
        nr, nc = len(v0), len(v1)
    else:
        nc = min(len(rows), 6)
        nr = math.ceil(len(rows) / nc)
        place = {r["point"]: divmod(i, nc) for i, r in enumerate(rows)}
    case0 = next(iter(snaps.values()))[1]
    w, h = case0["specimen"]["width_mm"], case0["specimen"]["height_mm"]
    pw = 1.9
    fig = _figure(pw * nc + 0.4, pw * h / w * nr + 0.6 * nr + 0.3)
    axes = np.atleast_2d(fig.subplots(nr, nc, squeeze=False))
    for ax in axes.ravel():
        ax.set_axis_off()
    colours = np.array([INTACT_RGB, TENSILE_RGB, SHEAR_RGB])
    for r in rows:
        if r["point"] not in snaps:
            continue
        snap, case = snaps[r["point"]]
        i, j = place[r["point"]]
        ax = axes[i, j]
        xy = np.asarray(snap["positions"]) * 1e3
        mode = np.clip(np.asarray(snap["fail_mode"]).astype(int), 0, 2)
        dx = case["specimen"]["dx_mm"]
        in_per_mm = pw * 0.9 / w
        ax.scatter(xy[:, 0], xy[:, 1], c=colours[mode], marker="s", lw=0,
                   s=(1.05 * dx * in_per_mm * 72) ** 2)
        ax.set_xlim(-0.1 * w, 1.1 * w)
        ax.set_ylim(-0.05 * h, 1.05 * h)
        ax.set_aspect("equal")
        title = "\n".join(f"{k.split('.')[-1]} {_label_value(r[k])}" for k in keys)
        ax.set_title(title + f"\npeak {_num(r['peak_stress_MPa']):.1f} MPa", fontsize=7)
    fig.suptitle(f"study {study.name}: final state (grey intact, red tensile, blue shear)",
                 fontsize=8)
    fig.tight_layout()
    return _save(fig, Path(path), dpi=100)

