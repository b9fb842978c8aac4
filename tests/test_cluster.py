"""Studies and maps as independent submitit jobs: LocalExecutor (subprocesses, as on a cluster
node) for a tiny two-group study, DebugExecutor for the in-process path and the multi-job split."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("submitit")

from rocksph_jax import studies as study  # noqa: E402
from rocksph_jax.studies import cluster  # noqa: E402

TINY = ["specimen.width_mm=10", "specimen.height_mm=20", "specimen.dx_mm=2", "flaws=[]",
        "numerics.chunk_steps=120"]


def two_group_study() -> study.Study:
    # final strain changes the step count: two compile groups -> two jobs
    raw = {"study": {"name": "c", "set": TINY, "snapshots": 0, "trend": "loading.final_strain"},
           "sweep": {"loading.final_strain": [0.002, 0.0025]}}
    return study.study_from_dict(raw)


def _square(x):
    return x * x


def test_split_points_keeps_groups():
    raw = {"study": {"name": "g", "set": TINY},
           "sweep": {"loading.final_strain": [0.002, 0.0025, 0.003],
                     "material.cohesion_MPa": [5.0, 6.0]}}
    s = study.study_from_dict(raw)
    groups = cluster.split_points(s)
    assert groups == [[0, 1], [2, 3], [4, 5]]
    two = cluster.split_points(s, jobs=2)
    assert len(two) == 2 and sorted(sum(two, [])) == list(range(6))
    assert all(set(g) <= set(b) or not set(g) & set(b) for g in groups for b in two)
    with pytest.raises(ValueError, match="executor"):
        cluster.make_executor("pbs", "x")


def test_submit_study_local_executor(tmp_path):
    s = two_group_study()
    res = cluster.submit_study(s, tmp_path / "out", executor="local", timeout_min=10)
    assert not res.pending and len(res.rows) == 2
    assert all(r["status"] == "ok" for r in res.rows)
    assert (tmp_path / "out" / "summary.csv").is_file()
    assert (tmp_path / "out" / "trend.png").is_file()
    assert len(list((tmp_path / "out" / "submitit").glob("*_result.pkl"))) == 2
    # the same numbers as an in-process (debug executor) submission, which skips nothing new
    again = cluster.submit_study(s, tmp_path / "out", executor="debug")
    assert [r["peak_stress_MPa"] for r in again.rows] == [r["peak_stress_MPa"] for r in res.rows]


def test_submit_map_local_and_debug(tmp_path):
    assert cluster.submit_map(_square, [1, 2, 3], executor="local", folder=tmp_path) == [1, 4, 9]
    assert cluster.submit_map(_square, np.arange(3), executor="debug", folder=tmp_path) == [0, 1, 4]
