"""Running a study: its points grouped by compile layout, run as batches, each point's
folder written by the one run-file writer (`rocksph_jax.run.records.write_run_files`)."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path

from rocksph_jax import io
from rocksph_jax.case import config
from rocksph_jax.run import batch, records, signals
from rocksph_jax.studies.spec import Point, Study, study_to_toml
from rocksph_jax.studies.summary import StudyResult, collect, collect_rows, stored_row, summarise

__all__ = ["plan", "run_study"]

def build_points(study: Study, only: Sequence[int] | None) -> dict[int, config.Setup]:
    idx = range(len(study.points)) if only is None else only
    out = {}
    for i in idx:
        p = study.points[i]
        if p.case["numerics"]["dtype"] == "float64":
            import jax

            jax.config.update("jax_enable_x64", True)
        out[i] = config.build(p.case)
    return out


def plan(study: Study, only: Sequence[int] | None = None) -> list[list[int]]:
    """The compile groups of the study's points (indices into study.points)."""
    setups = build_points(study, only)
    idx = list(setups)
    return [[idx[j] for j in g] for g in batch.group_setups([setups[i] for i in idx])]


def write_point(out: Path, point: Point, setup: config.Setup, res: batch.MemberResult,
                 figures: bool) -> dict:
    d = out / "runs" / point.name
    d.mkdir(parents=True, exist_ok=True)
    case_toml = config.case_to_toml(point.case)
    meta = records.run_meta(setup, res.params)
    records.write_run_files(d, meta, res.curve, res.snapshots, res.model, res.state, case=True)
    if figures:
        from rocksph_jax.report import figures as plotting

        plotting.plot_run(io.read_run(d / "run.h5"), d)
    info = {"n_particles": setup.particles.n, "n_steps": setup.n_steps, "wall_s": res.wall_s,
            "mode": res.mode, "error": res.error, "dt_s": setup.dt_s}
    row = summarise(point, info, res.curve, res.first_failure_steps, res.chunk_stats)
    payload = {"row": row, "info": info, "case_toml": case_toml,
               "chunk_stats": res.chunk_stats, "first_failure_steps": res.first_failure_steps}
    with io.atomic_path(d / "result.json") as tmp:
        tmp.write_text(json.dumps(payload, indent=1, default=float))
    return row


def run_study(
    study: Study,
    out_dir: str | Path,
    *,
    batch_mode: str | None = None,
    progress: bool = True,
    resume: bool = True,
    only: Sequence[int] | None = None,
    finalize: bool = True,
) -> StudyResult:
    """Run the study's points (all, or the indices `only`) and write every output.

    `resume`: skip points whose `result.json` holds a result for the same case. `finalize`:
    write summary.csv/.md and the figures from every point that has a result (cluster jobs
    that each run a share pass False and `collect` once at the end).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with io.atomic_path(out / "study.toml") as tmp:  # jobs of one study may write it at once
        tmp.write_text(study_to_toml(study))
    mode = batch_mode or study.batch
    t0 = time.perf_counter()
    todo = [i for i in (range(len(study.points)) if only is None else only)
            if not (resume and stored_row(out, study.points[i]) is not None)]
    setups = build_points(study, todo)
    groups = [[todo[j] for j in g] for g in batch.group_setups([setups[i] for i in todo])]
    total = sum(setups[i].n_steps for i in todo)
    bar = signals.Progress(total, f"study {study.name}", progress and total > 0)
    done = [0]

    def tick(n: int) -> None:
        done[0] += n
        bar.update(min(done[0], total), f"({len(groups)} group(s), {len(todo)} run(s))")

    for g in groups:
        def write(j: int, res: batch.MemberResult, g=g) -> None:  # each point as it finishes
            i = g[j]
            write_point(out, study.points[i], setups[i], res, study.figures)

        batch.run_batch([setups[i] for i in g], mode=mode, snapshots=study.snapshots,
                        on_progress=tick, on_result=write)
    res = collect(study, out) if finalize else collect_rows(study, out)
    res.wall_s = time.perf_counter() - t0
    return res

