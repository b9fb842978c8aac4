"""Beyond one machine: studies and multi-start fits as independent jobs through submitit.

No home-made scheduler: the jobs go to the one the user already has. `executor` is

* `"local"` (default): `submitit.LocalExecutor`, one subprocess per job on this machine;
* `"slurm"`: `submitit.AutoExecutor(cluster="slurm")` (`sbatch` must be on the PATH); SLURM
  options as keyword arguments with submitit's names (`timeout_min`, `cpus_per_task`,
  `gpus_per_node`, `mem_gb`, `slurm_partition`, `slurm_array_parallelism`, ...);
* `"auto"`: SLURM where `sbatch` exists, else local;
* `"debug"`: `submitit.DebugExecutor`, in this process (for tests and debugging).

`submit_study(study, out_dir)` splits the study's points into jobs along its compile groups
(`study.plan`: points that share one compile stay in one job, so a GPU job still batches
them), each job runs `study.run_study(..., only=its points, finalize=False)` into the shared
`out_dir` (one `runs/<point>/` folder per point, written atomically), and `collect` writes the
summary and figures once every job is done (`wait=True`), or later with
`rocksph study STUDY.toml --out DIR --collect`. Finished points are skipped when a job is
resubmitted. `submit_map` does the same for any function
(`calibration.multistart.submit_multi_start` runs calibration fits from several starts).

Needs the optional extra `cluster` (submitit): `pip install rocksph_jax[cluster]`.
"""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from rocksph_jax import studies as study_mod

__all__ = ["make_executor", "split_points", "submit_study", "StudySubmission", "submit_map"]


def _submitit():
    try:
        import submitit
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError("cluster jobs need the optional extra 'cluster': pip install "
                          "'rocksph_jax[cluster]' (submitit)") from err
    return submitit


def make_executor(executor: str = "local", folder: str | Path = "runs/submitit",
                  **params: Any):
    """A submitit executor of the given kind with `params` (submitit names) applied."""
    submitit = _submitit()
    folder = Path(folder)
    if executor == "auto":
        executor = "slurm" if shutil.which("sbatch") else "local"
    if executor == "local":
        ex = submitit.LocalExecutor(folder=folder)
    elif executor == "debug":
        ex = submitit.DebugExecutor(folder=folder)
    elif executor == "slurm":
        if not shutil.which("sbatch"):
            raise ValueError("executor = 'slurm' but sbatch is not on the PATH; allowed here: "
                             "'local', 'debug' (or 'auto')")
        ex = submitit.AutoExecutor(folder=folder, cluster="slurm")
    else:
        raise ValueError(f"executor = {executor!r}: allowed 'local', 'slurm', 'auto', 'debug'")
    params = dict(params)
    params.setdefault("timeout_min", 24 * 60)
    ex.update_parameters(**params)
    return ex


def split_points(study: study_mod.Study, jobs: int | None = None,
                 only: Sequence[int] | None = None) -> list[list[int]]:
    """Point indices per job: one job per compile group (jobs=None), or the groups packed into
    `jobs` jobs of about equal work (particles x steps), never splitting a group."""
    from rocksph_jax.case import config

    groups = study_mod.plan(study, only)
    if jobs is None or jobs >= len(groups):
        return groups
    if jobs < 1:
        raise ValueError(f"jobs = {jobs!r} is out of range: allowed >= 1")
    work = []
    for g in groups:
        s = config.build(study.points[g[0]].case)
        work.append(len(g) * s.particles.n * s.n_steps)
    bins: list[list[int]] = [[] for _ in range(jobs)]
    load = [0] * jobs
    for gi in sorted(range(len(groups)), key=lambda i: -work[i]):
        j = load.index(min(load))
        bins[j].extend(groups[gi])
        load[j] += work[gi]
    return [sorted(b) for b in bins if b]


def _study_job(study: study_mod.Study, out_dir: str, only: list[int],
               batch_mode: str | None) -> list[dict]:
    """What one job runs (module level: submitit pickles it by reference)."""
    res = study_mod.run_study(study, out_dir, batch_mode=batch_mode, progress=False,
                              only=only, finalize=False)
    names = {study.points[i].name for i in only}
    return [r for r in res.rows if r["point"] in names]


@dataclasses.dataclass
class StudySubmission:
    study: study_mod.Study
    out_dir: Path
    jobs: list  # submitit jobs
    points: list[list[int]]  # point indices per job

    @property
    def job_ids(self) -> list[str]:
        return [j.job_id for j in self.jobs]

    def done(self) -> bool:
        return all(j.done() for j in self.jobs)

    def wait(self) -> study_mod.StudyResult:
        """Wait for every job (re-raising a job's error), then collect the summary."""
        for j in self.jobs:
            j.result()
        return study_mod.collect(self.study, self.out_dir)


def submit_study(
    study: study_mod.Study | str | Path,
    out_dir: str | Path,
    *,
    executor: str = "local",
    jobs: int | None = None,
    batch_mode: str | None = None,
    folder: str | Path | None = None,
    wait: bool = True,
    only: Sequence[int] | None = None,
    **executor_params: Any,
) -> StudySubmission | study_mod.StudyResult:
    """Run a study as independent jobs (see the module docstring).

    `study`: a Study or a study file. `jobs`: number of jobs (default: one per compile group).
    `folder`: submitit's log folder (default `<out_dir>/submitit`). Returns the StudyResult
    (wait=True) or the StudySubmission (wait=False; `.wait()` later).
    """
    if not isinstance(study, study_mod.Study):
        study = study_mod.load_study(study)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ex = make_executor(executor, folder or out / "submitit", **executor_params)
    parts = split_points(study, jobs, only)
    ex.update_parameters(name=f"rocksph-{study.name}")
    if executor == "debug":
        js = [ex.submit(_study_job, study, str(out), p, batch_mode) for p in parts]
    else:
        with ex.batch():  # one SLURM array when on SLURM
            js = [ex.submit(_study_job, study, str(out), p, batch_mode) for p in parts]
    sub = StudySubmission(study, out, js, parts)
    return sub.wait() if wait else sub


def submit_map(fn: Callable, items: Iterable[Any], *, executor: str = "local",
               folder: str | Path = "runs/submitit", wait: bool = True,
               **executor_params: Any) -> list:
    """`fn(item)` for every item, one job each (a SLURM array on SLURM). Returns the results
    (wait=True) or the submitit jobs."""
    ex = make_executor(executor, folder, **executor_params)
    items = list(items)
    if executor == "debug":
        js = [ex.submit(fn, it) for it in items]
    else:
        js = ex.map_array(fn, items)
    return [j.result() for j in js] if wait else js
