"""Seed ensembles of heterogeneous rock: a study whose sweep includes `material.seed`.

`spec.with_seeds(raw, n)` adds the sweep `material.seed = [0 .. n-1]` to a study file's
contents (or makes a seed study of a plain case file): `rocksph study FILE --seeds N`. The seeds
share one compile layout, so they run as one batch (`run.batch`: vmapped on an accelerator).

`write_ensemble` (called by `summary.collect` for such a study) groups the points by the other
sweep keys and writes, per group, the mean and the sample standard deviation (ddof 1) over the
seeds of the peak stress, the strain at the peak, the crack initiation stress and strain, and
the mean curve with its std band on a common strain grid:

* `ensemble.csv` / `ensemble.md`: one row per group (n seeds, mean, std, min, max);
* `ensemble_curves.csv`: strain, then mean and std stress (MPa) of each group;
* `ensemble.png`: the mean curves with a +-1 std band, every seed's curve thin behind them.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rocksph_jax import io
from rocksph_jax.studies.figures import _figure, _num, _save
from rocksph_jax.studies.spec import SEED_KEY, Study

__all__ = ["STAT_COLUMNS", "ensemble_rows", "mean_curve", "write_ensemble"]

STAT_COLUMNS = ("peak_stress_MPa", "peak_strain", "crack_initiation_stress_MPa",
                "crack_initiation_strain", "modulus_GPa")
_GRID_POINTS = 200


def _groups(study: Study, rows: Sequence[Mapping[str, Any]]) -> dict[str, list[Mapping]]:
    others = [k for k in study.keys if k != SEED_KEY]
    out: dict[str, list[Mapping]] = {}
    for r in rows:
        label = ", ".join(f"{k} = {r[k]}" for k in others) or "all seeds"
        out.setdefault(label, []).append(r)
    return out


def _stats(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray([x for x in values if math.isfinite(x)], float)
    if v.size == 0:
        return {"mean": math.nan, "std": math.nan, "min": math.nan, "max": math.nan}
    std = float(np.std(v, ddof=1)) if v.size > 1 else math.nan
    return {"mean": float(v.mean()), "std": std, "min": float(v.min()), "max": float(v.max())}


def ensemble_rows(study: Study, rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per group of points that differ only in the seed: n_seeds and, for each of
    `STAT_COLUMNS`, `<col>_mean`, `_std` (ddof 1), `_min`, `_max`."""
    out = []
    for label, members in _groups(study, rows).items():
        row: dict[str, Any] = {"group": label, "n_seeds": len(members)}
        for col in STAT_COLUMNS:
            for name, v in _stats([_num(r.get(col)) for r in members]).items():
                row[f"{col}_{name}"] = v
        out.append(row)
    return out


def mean_curve(curves: Sequence[Mapping[str, np.ndarray]], grid: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(strain (G,), mean stress (G,) MPa, std (G,) MPa, ddof 1) of curves on the strain grid
    (default: 200 points up to the smallest final strain of the members; linear interpolation)."""
    if grid is None:
        grid = np.linspace(0.0, min(float(c["axial_strain"][-1]) for c in curves), _GRID_POINTS)
    ys = np.stack([np.interp(grid, c["axial_strain"], c["axial_stress_MPa"]) for c in curves])
    std = ys.std(axis=0, ddof=1) if len(curves) > 1 else np.full_like(grid, np.nan)
    return grid, ys.mean(axis=0), std


def _markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    lines = ["| group | seeds | peak mean (MPa) | peak std (MPa) | peak min-max (MPa) | "
             "strain at peak (%) | crack init. mean (MPa) | crack init. std (MPa) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['group']} | {r['n_seeds']} | {r['peak_stress_MPa_mean']:.2f} | "
            f"{r['peak_stress_MPa_std']:.2f} | {r['peak_stress_MPa_min']:.2f}-"
            f"{r['peak_stress_MPa_max']:.2f} | {100 * r['peak_strain_mean']:.3f} | "
            f"{r['crack_initiation_stress_MPa_mean']:.2f} | "
            f"{r['crack_initiation_stress_MPa_std']:.2f} |")
    return "\n".join(lines) + "\n"


def _plot(study: Study, groups, bands, curves, path: Path) -> Path:
    fig = _figure(6.4, 4.4)
    ax = fig.add_subplot()
    for k, (label, members) in enumerate(groups.items()):
        color = f"C{k % 10}"
        for r in members:
            c = curves[r["point"]]
            ax.plot(100 * c["axial_strain"], c["axial_stress_MPa"], color=color, lw=0.4,
                    alpha=0.35)
        e, m, s = bands[label]
        ax.fill_between(100 * e, m - s, m + s, color=color, alpha=0.25, lw=0)
        ax.plot(100 * e, m, color=color, lw=1.8, label=f"{label}: mean +- std, "
                f"{len(members)} seeds")
    ax.set_xlabel("axial strain (%, compression +)")
    ax.set_ylabel("axial stress (MPa, compression +)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"study {study.name}: seed ensemble", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def write_ensemble(study: Study, rows: Sequence[Mapping[str, Any]],
                   curves: Mapping[str, Mapping[str, np.ndarray]], out: Path) -> list[Path]:
    """Write ensemble.csv, ensemble.md, ensemble_curves.csv and ensemble.png (see the module
    docstring); nothing for a study without a seed sweep. Returns the files written."""
    if SEED_KEY not in study.sweep or not rows:
        return []
    stats = ensemble_rows(study, rows)
    cols = ["group", "n_seeds"] + [f"{c}_{s}" for c in STAT_COLUMNS
                                   for s in ("mean", "std", "min", "max")]
    with io.atomic_path(out / "ensemble.csv") as tmp, open(tmp, "w", newline="") as f:
        f.write(f"# rocksph_jax study {study.name!r}: seed ensembles (std with ddof 1); "
                "stresses MPa compression positive, strains fractions, modulus GPa\n")
        w = csv.DictWriter(f, cols)
        w.writeheader()
        for r in stats:
            w.writerow(r)
    with io.atomic_path(out / "ensemble.md") as tmp:
        tmp.write_text(_markdown(stats))
    files = [out / "ensemble.csv", out / "ensemble.md"]
    groups = {g: [r for r in m if r["point"] in curves] for g, m in _groups(study, rows).items()}
    groups = {g: m for g, m in groups.items() if m}
    if not groups:
        return files
    e_end = min(float(curves[r["point"]]["axial_strain"][-1]) for m in groups.values() for r in m)
    grid = np.linspace(0.0, e_end, _GRID_POINTS)  # one grid for every group
    bands = {g: mean_curve([curves[r["point"]] for r in m], grid) for g, m in groups.items()}
    with io.atomic_path(out / "ensemble_curves.csv") as tmp, open(tmp, "w", newline="") as f:
        f.write("# mean and std (ddof 1) over the seeds of each group, on a common strain grid; "
                "MPa compression positive\n")
        labels = list(bands)
        f.write(",".join(["axial_strain"] + [f"mean_MPa[{g}]" for g in labels]
                         + [f"std_MPa[{g}]" for g in labels]).replace(", ", ";") + "\n")
        for i, e in enumerate(grid):
            vals = [e] + [bands[g][1][i] for g in labels] + [bands[g][2][i] for g in labels]
            f.write(",".join(f"{v:.8g}" for v in vals) + "\n")
    files.append(out / "ensemble_curves.csv")
    files.append(_plot(study, groups, bands, curves, out / "ensemble.png"))
    return files
