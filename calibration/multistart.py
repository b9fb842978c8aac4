"""Multi-start fits as cluster jobs: one `calibration.fit.fit` per start, through the executors
of `rocksph_jax.studies.cluster` (SLURM via submitit, or local processes).

Lives in calibration (not in rocksph_jax) so that rocksph_jax never imports calibration: only
the command line (`rocksph_jax.cli`) joins the two.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from calibration.fit import fit
from rocksph_jax.studies.cluster import make_executor

__all__ = ["submit_multi_start"]


def _fit_job(problem, z0, fit_kwargs):
    return fit(problem, z0, **fit_kwargs)


def submit_multi_start(problem, starts: Sequence[Any], *, executor: str = "local",
                       folder: str | Path = "runs/submitit", wait: bool = True,
                       executor_params: dict | None = None, **fit_kwargs: Any):
    """`calibration.fit.fit(problem, z0, **fit_kwargs)` from every start as one job each.

    Returns (best FitResult by loss, all FitResults) when waiting, else the jobs. A
    `state_file` in fit_kwargs gets a `.startN` suffix per job, so each job can resume.
    """
    ex = make_executor(executor, folder, **(executor_params or {}))
    js = []
    for i, z0 in enumerate(starts):
        kw = dict(fit_kwargs)
        if kw.get("state_file") is not None:
            kw["state_file"] = f"{kw['state_file']}.start{i}"
        js.append(ex.submit(_fit_job, problem, z0, kw))
    if not wait:
        return js
    results = [j.result() for j in js]
    return min(results, key=lambda r: r.loss), results
