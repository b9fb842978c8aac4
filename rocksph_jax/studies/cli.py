"""`rocksph study STUDY.toml`: the command-line front of `rocksph_jax.studies`
(added to the CLI's subparsers by `rocksph_jax.cli`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from rocksph_jax.run import batch
from rocksph_jax.studies import spec
from rocksph_jax.studies.figures import _num
from rocksph_jax.studies.run import build_points, plan, run_study
from rocksph_jax.studies.spec import load_study
from rocksph_jax.studies.summary import collect

__all__ = ["add_parser"]

def _parse_points(text: str | None, n: int) -> list[int] | None:
    if not text:
        return None
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        try:
            lo, hi = int(a), int(b or a)
        except ValueError:
            raise ValueError(f"--points {text!r}: expected indices like 0,2,5-7") from None
        if not (0 <= lo <= hi < n):
            raise ValueError(f"--points {text!r}: allowed indices 0..{n - 1}")
        out.extend(range(lo, hi + 1))
    return sorted(set(out))


def _cmd_study(args) -> int:
    study = load_study(args.study, args.set or [], seeds=args.seeds)
    out = Path(args.out or f"runs/studies/{study.name}")
    only = _parse_points(args.points, len(study.points))
    if args.group is not None:
        groups = plan(study, only)
        if not 0 <= args.group < len(groups):
            raise ValueError(f"--group {args.group}: allowed 0..{len(groups) - 1} (see --list)")
        only = groups[args.group]
    if args.list:
        groups = plan(study, only)
        setups = build_points(study, only)
        mode = batch.resolve_mode(args.batch or study.batch)
        print(f"study '{study.name}': {len(study.points)} point(s), {len(groups)} compile "
              f"group(s), batch mode {mode}; base case from {study.base_source}")
        for gi, g in enumerate(groups):
            for i in g:
                s = setups[i]
                print(f"  group {gi}  [{i}] {study.points[i].name}: {s.particles.n} particles, "
                      f"{s.n_steps} steps  ({' '.join(study.points[i].sets)})")
        return 0
    if args.collect:
        res = collect(study, out)
    else:
        res = run_study(study, out, batch_mode=args.batch, progress=not args.quiet,
                        resume=not args.fresh, only=only)
    for r in res.rows:
        vals = ", ".join(f"{k.split('.')[-1]} {r[k]}" for k in study.keys)
        print(f"{r['point']}: peak {_num(r['peak_stress_MPa']):.2f} MPa at strain "
              f"{_num(r['peak_strain']):.5f}, modulus {_num(r['modulus_GPa']):.3f} GPa, crack "
              f"initiation {_num(r['crack_initiation_stress_MPa']):.2f} MPa  [{vals}; "
              f"{r['status']}]")
    if res.pending:
        print(f"{len(res.pending)} point(s) without a result yet: " + ", ".join(res.pending))
    if res.files:
        print(f"outputs in {out}/: " + ", ".join(p.name for p in res.files) + ", runs/")
    return 0


def add_parser(sub) -> None:
    """Add `rocksph study` to the CLI's subparsers (called by rocksph_jax.cli)."""
    p = sub.add_parser(
        "study",
        help="run a parametric study (sweep over case keys); summary CSV, curves, trend plot",
        description=spec.__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  rocksph study examples/studies/flaw_length.toml --out runs/fl\n"
               "  rocksph study examples/studies/friction.toml --list\n"
               "  rocksph study examples/studies/cohesion.toml --set specimen.dx_mm=1",
    )
    p.add_argument("study", help="study TOML file ([study], [base] or study.base, [sweep])")
    p.add_argument("--out", help="output folder (default runs/studies/<study name>)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a key of the base case (repeatable), e.g. specimen.dx_mm=1")
    p.add_argument("--batch", choices=("auto", "vmap", "loop"),
                   help="how points sharing a layout run (default: the study's, else auto)")
    p.add_argument("--seeds", type=int, metavar="N",
                   help="seed ensemble: add the sweep material.seed = 0..N-1 (N >= 2; the file "
                        "may be a case file; needs material.heterogeneity = 'weibull')")
    p.add_argument("--points", help="run only these point indices, e.g. 0,2,4-6")
    p.add_argument("--group", type=int,
                   help="run only compile group N (see --list; one SLURM array task per group)")
    p.add_argument("--list", action="store_true", help="print the points and groups, run nothing")
    p.add_argument("--collect", action="store_true",
                   help="only gather the results already in --out into the summary and figures")
    p.add_argument("--fresh", action="store_true", help="rerun points that already have results")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_study)

