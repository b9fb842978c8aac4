"""The lab series: intact, flaw angle, flaw length and double flaws, both damage forms.

    python benchmarks/series.py --quick              # dx 2 mm, continuum form, 5 cases
    python benchmarks/series.py --dx 2 --seeds 4 --save /tmp/ser/dx2 --figures docs/figures/series
    python benchmarks/series.py --from /tmp/ser/dx2 --json    # rebuild the table from --save
    python benchmarks/series.py --from /tmp/ser/dx2 --remeasure   # ... with report.cracks anew
    python benchmarks/series.py --dx 1 --forms none --series intact,angle

The built-in case geometry (50 x 100 mm, 14 x 2 mm flaws, platen 0.2 m/s, CFL 0.3, float32):
the intact specimen; one flaw at 0, 15, 30, 45, 60, 75, 90 deg; flaw length 10 / 14 / 20 /
26 mm at 45 deg; the double flaws of examples/double_flaw_{a,b,c}.toml. Each case runs in the
paper's continuum form (heterogeneity "none", log10 k 29) and in the flaw form ("weibull",
log10 k 33, seeds 0 .. N-1 as one `run.batch`; per-seed numbers averaged, std with ddof 1).
Per row: peak (MPa), peak / the same form's intact peak, crack initiation stress (the first
chunk with a failed particle, as benchmarks/heterogeneity.py) and its ratio to the peak,
strain at peak, whether the run ended past the peak (final stress < 0.9 peak), the crack
pattern (`report.cracks`) read at failure: the first chunk after the peak whose stress is below
0.5 x peak (one snapshot per chunk), and the pattern word of the final state; particles, wall s.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from heterogeneity import crack_init_mpa

ROOT = Path(__file__).resolve().parents[1]
FORMS = {"none": (29.0, ['material.heterogeneity="none"']),
         "weibull": (33.0, ['material.heterogeneity="weibull"'])}
FINAL = {"intact": 0.008, "75 deg": 0.008, "90 deg": 0.008}  # final strain by case name
DEFAULT_FINAL = 0.006  # the other cases (their peaks are at 0.2-0.4 % strain)
LENGTH_REUSE = ("45 deg", "14 mm")  # the default flaw length at 45 deg
FAILURE_DROP = 0.5  # the crack pattern is read when the post-peak stress first falls below this


def cases(quick: bool) -> list[tuple[str, str, Path | None, list[str]]]:
    """(series, name, case file or None = built-in, --set overrides) of every row."""
    out = [("intact", "intact", None, ["flaws=[]"])]
    angles = (0, 45, 90) if quick else (0, 15, 30, 45, 60, 75, 90)
    out += [("angle", f"{a} deg", None, [f"flaws.0.angle_deg={a}"]) for a in angles]
    if not quick:
        # 14 mm at 45 deg is the 45 deg case: `aggregate` reuses it (LENGTH_REUSE)
        out += [("length", f"{L} mm", None, [f"flaws.0.length_mm={L}"]) for L in (10, 20, 26)]
    for arr in ("a",) if quick else ("a", "b", "c"):
        out.append(("double", f"double {arr}", ROOT / f"examples/double_flaw_{arr}.toml", []))
    return out


def _member(series, name, form, seed, setup, r) -> dict:
    from rocksph_jax.report.cracks import crack_pattern, slots_from_flaws

    c = r.curve
    s = np.asarray(c["axial_stress_MPa"], float)
    k = int(np.argmax(s))
    init = crack_init_mpa(r)
    sp = setup.specimen
    x0, slots = np.asarray(r.state.X0), slots_from_flaws(sp.flaws)
    e_fail, mode_fail = _at_failure(r, s, k)
    m = crack_pattern(x0, mode_fail, sp.dx_m, slots, sp.height_m)
    final = crack_pattern(x0, np.asarray(r.state.fail_mode), sp.dx_m, slots, sp.height_m)
    return {"series": series, "name": name, "form": form, "seed": seed,
            "dx_mm": sp.dx_m * 1e3, "dt_s": setup.dt_s, "peak_MPa": float(s[k]),
            "strain_at_peak": float(c["axial_strain"][k]), "crack_init_MPa": init,
            "final_strain": float(c["axial_strain"][-1]), "past_peak": bool(s[-1] < 0.9 * s[k]),
            "failure_strain": e_fail, "final_label": final["label"],
            "final_failed_fraction": final["failed_fraction"], "error": r.error, **m}


def _peak(r) -> tuple[np.ndarray, int]:
    s = np.asarray(r.curve["axial_stress_MPa"], float)
    return s, int(np.argmax(s))


def _at_failure(r, s: np.ndarray, k: int) -> tuple[float, np.ndarray]:
    """(axial strain, fail_mode (N,)) of the first snapshot after the peak whose stress is below
    FAILURE_DROP x peak (the specimen has failed); the final state if none is."""
    c = r.curve
    for sn in r.snapshots:
        t = float(sn["time_s"])
        if t > float(c["time_s"][k]) and np.interp(t, c["time_s"], s) < FAILURE_DROP * s[k]:
            return float(np.interp(t, c["time_s"], c["axial_strain"])), np.asarray(sn["fail_mode"])
    return float(c["axial_strain"][-1]), np.asarray(r.state.fail_mode)


def run_case(series, name, path, sets, dx_mm, form, n_seeds, save: Path | None) -> list[dict]:
    """Run one case in one form; returns one dict per member (seed)."""
    from rocksph_jax import build, load_case
    from rocksph_jax.run import batch

    log10_k, extra = FORMS[form]
    base = [f"specimen.dx_mm={dx_mm}", "numerics.chunk_steps=200",
            f"loading.final_strain={FINAL.get(name, DEFAULT_FINAL)}",
            f"material.weibull_log10_k={log10_k}", *extra, *sets]
    seeds = list(range(n_seeds)) if form == "weibull" else [0]
    setups = [build(load_case(path, [*base, f"material.seed={i}"])) for i in seeds]
    t0 = time.perf_counter()
    res = batch.run_batch(setups, snapshots=setups[0].n_steps // setups[0].chunk_steps)
    wall = (time.perf_counter() - t0) / len(res)
    out = []
    for seed, st, r in zip(seeds, setups, res, strict=True):
        m = _member(series, name, form, seed, st, r)
        m["wall_s"] = round(wall, 1)
        out.append(m)
        if save is not None:
            tag = f"{name.replace(' ', '_')}_{form}_{seed}"
            np.savez_compressed(save / f"{tag}.npz", X0=np.asarray(r.state.X0),
                                fail_mode=np.asarray(r.state.fail_mode),
                                fail_mode_at_failure=_at_failure(r, *_peak(r))[1],
                                strain=r.curve["axial_strain"],
                                stress_MPa=r.curve["axial_stress_MPa"])
            with open(save / "members.jsonl", "a") as f:
                f.write(json.dumps({**m, "npz": f"{tag}.npz"}) + "\n")
    return out


def remeasure(members: list[dict], save: Path) -> None:
    """Recompute every member's crack measures from its saved fail maps (`--save` .npz), in
    place: a changed `report.cracks` needs no rerun. The flaw geometry is rebuilt from the case."""
    from rocksph_jax import build, load_case
    from rocksph_jax.report.cracks import crack_pattern, slots_from_flaws

    table = {name: (path, sets) for _, name, path, sets in cases(False)}
    specimens: dict[tuple, Any] = {}
    for m in members:
        key = (m["name"], m["dx_mm"])
        if key not in specimens:
            path, sets = table[m["name"]]
            specimens[key] = build(load_case(path, [f"specimen.dx_mm={m['dx_mm']}",
                                                    *sets])).specimen
        sp = specimens[key]
        d = np.load(save / m["npz"])
        slots = slots_from_flaws(sp.flaws)
        m.update(crack_pattern(d["X0"], d["fail_mode_at_failure"], sp.dx_m, slots, sp.height_m))
        m["final_label"] = crack_pattern(d["X0"], d["fail_mode"], sp.dx_m, slots,
                                         sp.height_m)["label"]


def _mean_std(v: list[float]) -> tuple[float, float]:
    a = np.asarray([x for x in v if np.isfinite(x)], float)
    if not a.size:
        return float("nan"), float("nan")
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else float("nan")


def _number(name: str) -> float:
    try:
        return float(name.split()[0])
    except ValueError:
        return 0.0


def aggregate(members: list[dict]) -> list[dict]:
    """One row per (case, form): means and stds over the seeds; booleans as fractions; the
    label as 'word n/N' (its most common value)."""
    groups: dict[tuple, list[dict]] = collections.OrderedDict()
    for m in members:
        groups.setdefault((m["series"], m["name"], m["form"]), []).append(m)
    for form in FORMS:  # the length series' 14 mm row is the 45 deg row
        if ("angle", LENGTH_REUSE[0], form) in groups:
            groups[("length", LENGTH_REUSE[1], form)] = groups[("angle", LENGTH_REUSE[0], form)]
    order = {s: i for i, s in enumerate(("intact", "angle", "length", "double"))}
    groups = collections.OrderedDict(sorted(groups.items(), key=lambda kv: (
        order.get(kv[0][0], 9), _number(kv[0][1]), kv[0][1], kv[0][2])))
    intact = {f: np.mean([m["peak_MPa"] for m in g]) for (s, _, f), g in groups.items()
              if s == "intact"}
    rows = []
    for (series, name, form), g in groups.items():
        row = {"series": series, "name": name, "form": form, "n": len(g), "dx_mm": g[0]["dx_mm"],
               "dt_s": g[0]["dt_s"], "n_particles": g[0]["n_particles"]}
        for key in ("peak_MPa", "crack_init_MPa", "strain_at_peak", "tensile_fraction",
                    "shear_fraction", "n_clusters", "wall_s"):
            row[key], row[key.replace("_MPa", "") + "_std" + ("_MPa" if "MPa" in key else "")] = (
                _mean_std([m[key] for m in g]))
        row["peak_over_intact"] = row["peak_MPa"] / intact[form] if form in intact else np.nan
        row["init_over_peak"] = float(np.nanmean([m["crack_init_MPa"] / m["peak_MPa"]
                                                  for m in g]))
        for key in ("past_peak", "through_going", "coalesced"):
            row[key] = float(np.mean([m[key] for m in g]))
        ang = [a for m in g for a in m["tip_crack_angle_deg"] if np.isfinite(a)]
        row["tip_angle_deg"] = float(np.mean(ang)) if ang else float("nan")
        for key, col in (("tip_crack_elongation", "tip_elongation"),
                         ("tip_crack_tensile_share", "tip_tensile_share"),
                         ("tip_tensile_angle_deg", "tip_tensile_angle_deg"),
                         ("tip_shear_angle_deg", "tip_shear_angle_deg")):
            v = [a for m in g for a in m.get(key, []) if np.isfinite(a)]
            row[col] = float(np.mean(v)) if v else float("nan")
        for key in ("label", "final_label"):
            word, cnt = collections.Counter(m[key] for m in g).most_common(1)[0]
            row[key] = word if len(g) == 1 else f"{word} {cnt}/{len(g)}"
        row["failure_strain"] = float(np.mean([m["failure_strain"] for m in g]))
        rows.append(row)
    return rows


def print_table(rows: list[dict]) -> None:
    """Two markdown tables: strength (peak, crack initiation) and crack pattern."""
    print("| series | case | form | n | peak (MPa) | peak / intact | crack init (MPa) | "
          "init / peak | strain at peak (%) | past peak | particles | wall s |")
    print("|" + "---|" * 12)
    for r in rows:
        pk = f"{r['peak_MPa']:.2f}" + (f" +- {r['peak_std_MPa']:.2f}" if r["n"] > 1 else "")
        print(f"| {r['series']} | {r['name']} | {r['form']} | {r['n']} | {pk} | "
              f"{r['peak_over_intact']:.2f} | {r['crack_init_MPa']:.2f} | "
              f"{r['init_over_peak']:.2f} | {100 * r['strain_at_peak']:.3f} | "
              f"{r['past_peak']:.2g} | {r['n_particles']} | {r['wall_s']:.0f} |")
    print()
    print("| series | case | form | tensile % | shear % | clusters | through-going | "
          "coalesced | tip-crack angle (deg) | elongation | tip tensile share | tensile / "
          "shear tip angle (deg) | pattern | read at strain (%) | pattern at end |")
    print("|" + "---|" * 15)
    for r in rows:
        print(f"| {r['series']} | {r['name']} | {r['form']} | "
              f"{100 * r['tensile_fraction']:.1f} | {100 * r['shear_fraction']:.1f} | "
              f"{r['n_clusters']:.1f} | {r['through_going']:.2g} | {r['coalesced']:.2g} | "
              f"{r['tip_angle_deg']:.0f} | {r['tip_elongation']:.1f} | "
              f"{r['tip_tensile_share']:.2f} | {r['tip_tensile_angle_deg']:.0f} / "
              f"{r['tip_shear_angle_deg']:.0f} | {r['label']} | "
              f"{100 * r['failure_strain']:.3f} | "
              f"{r['final_label']} |", flush=True)


def figures(save: Path, members: list[dict], out: Path) -> None:
    """Per series: curves (continuum solid, flaw-form seed 0 dashed) and final fail maps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    for series in dict.fromkeys(m["series"] for m in members):
        if series == "intact":
            continue
        names = sorted(dict.fromkeys(m["name"] for m in members if m["series"] == series),
                       key=_number)
        names = ["intact", *names]
        sel = {(m["name"], m["form"]): m for m in members if m["seed"] == 0}
        fig, ax = plt.subplots(figsize=(6, 3.6), dpi=90)
        for i, name in enumerate(names):
            for form, ls in (("none", "-"), ("weibull", "--")):
                if (name, form) in sel:
                    d = np.load(save / sel[name, form]["npz"])
                    ax.plot(100 * d["strain"], d["stress_MPa"], ls, color=f"C{i}", lw=1,
                            label=f"{name} ({form})" if form == "none" else None)
        ax.set(xlabel="axial strain (%)", ylabel="axial stress (MPa)",
               title=f"{series}: continuum (solid), flaw form seed 0 (dashed)")
        ax.legend(fontsize=6, ncol=2)
        fig.tight_layout()
        fig.savefig(out / f"{series}_curves.png")
        plt.close(fig)
        forms = [f for f in ("none", "weibull") if any((n, f) in sel for n in names)]
        fig, axes = plt.subplots(len(forms), len(names), figsize=(1.1 * len(names) + 0.4,
                                 2.3 * len(forms)), dpi=90, squeeze=False)
        for row, form in enumerate(forms):
            for col, name in enumerate(names):
                a = axes[row, col]
                a.set_axis_off()
                if (name, form) not in sel:
                    continue
                d, m = np.load(save / sel[name, form]["npz"]), sel[name, form]
                fm = np.clip(d["fail_mode_at_failure"], 0, 2)
                cols = np.array(["0.85", "tab:blue", "tab:red"])[fm]
                a.scatter(1e3 * d["X0"][:, 0], 1e3 * d["X0"][:, 1], s=2.2, c=cols, marker="s",
                          linewidths=0)
                a.set_aspect("equal")
                a.set_title(f"{name}\n{form}: {m['label']}", fontsize=6)
        fig.suptitle(f"{series}: at failure (blue tensile, red shear)", fontsize=8)
        fig.tight_layout()
        fig.savefig(out / f"{series}_fail_maps.png")
        plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="dx 2 mm, continuum form, 5 cases")
    ap.add_argument("--json", action="store_true", help="print one JSON list of rows")
    ap.add_argument("--dx", type=float, default=2.0, help="lattice spacing (mm)")
    ap.add_argument("--seeds", type=int, default=4, help="flaw-form seeds (>= 2)")
    ap.add_argument("--forms", default="none,weibull", help="comma-separated damage forms")
    ap.add_argument("--series", default="intact,angle,length,double",
                    help="comma-separated series to run")
    ap.add_argument("--only", help="comma-separated case names to run (e.g. '75 deg,90 deg')")
    ap.add_argument("--save", type=Path, help="write each member's result to this folder")
    ap.add_argument("--from", dest="load", type=Path, help="rebuild the rows from a --save folder")
    ap.add_argument("--remeasure", action="store_true",
                    help="with --from: recompute the crack measures from the saved fail maps")
    ap.add_argument("--figures", type=Path, help="write per-series PNGs here (needs --save/--from)")
    args = ap.parse_args(argv)
    forms = ["none"] if args.quick else args.forms.split(",")
    if args.seeds < 2 or any(f not in FORMS for f in forms):
        print("series.py: --seeds must be >= 2 and --forms a list of none, weibull",
              file=sys.stderr)
        return 2
    save = args.load or args.save
    if args.load is not None:
        members = [json.loads(x) for x in open(args.load / "members.jsonl")]
        if args.remeasure:
            remeasure(members, args.load)
    else:
        if save is not None:
            save.mkdir(parents=True, exist_ok=True)
        members = []
        for series, name, path, sets in cases(args.quick):
            if series not in args.series.split(",") or (
                    args.only and name not in args.only.split(",")):
                continue
            for form in forms:
                new = run_case(series, name, path, sets, 2.0 if args.quick else args.dx, form,
                               args.seeds, save)
                members += new
                if not args.json:
                    print(f"# {name} {form}: peaks "
                          + ", ".join(f"{m['peak_MPa']:.2f}" for m in new)
                          + f" MPa, {new[0]['label']}, {new[0]['wall_s']} s/run", flush=True)
    rows = aggregate(members)
    if args.figures is not None and save is not None:
        figures(save, members, args.figures)
    if args.json:
        print(json.dumps([{k: None if isinstance(v, float) and not np.isfinite(v) else v
                           for k, v in r.items()} for r in rows], indent=1, default=float))
    else:
        print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
