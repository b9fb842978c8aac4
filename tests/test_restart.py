"""Nothing lost: a run killed mid-way (SIGTERM) leaves a valid run file with what was done, and
`rocksph run --restart RUN.h5` continues it to the same final curve and state, bit for bit
(float64), as an uninterrupted run of the same case.

Tiny float64 case (10 x 20 mm, dx 2 mm, 50 particles, 1,340 steps in 67 chunks of 20 steps),
the run file rewritten after every chunk (ROCKSPH_SAVE_EVERY_S=0). The reference and the
interrupted run go as two concurrent subprocesses; the restart is a third.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from rocksph_jax import cli, io
from rocksph_jax.case import config

CASE = """\
[meta]
name = "tiny64"
[specimen]
width_mm = 10
height_mm = 20
dx_mm = 2
[loading]
final_strain = 0.006
[numerics]
dtype = "float64"
record_every = 20
chunk_steps = 20
"""


def _cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "rocksph_jax.cli", "run", *args, "--quiet", "--no-figures"]


def _env() -> dict[str, str]:
    env = dict(os.environ, ROCKSPH_SAVE_EVERY_S="0")
    env.pop("JAX_ENABLE_X64", None)  # the CLI must enable x64 itself for a float64 case
    return env


def _progress(run_file: Path) -> tuple[int, int] | None:
    """(restart step, curve rows) of a run file being rewritten, None while absent."""
    if not run_file.exists():
        return None
    try:
        with h5py.File(run_file, "r") as f:
            return int(f["restart"]["step"][()]), len(f["curve"]["time_s"])
    except (OSError, KeyError):  # replaced between exists() and open
        return None


def _bits(a) -> tuple:
    a = np.asarray(a)
    return a.dtype.str, a.shape, a.tobytes()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Reference run, interrupted run (SIGTERM) and its restart; returns what they left."""
    tmp_path = tmp_path_factory.mktemp("restart")
    case = tmp_path / "tiny64.toml"
    case.write_text(CASE)
    n_steps = config.build(config.load_case(case)).n_steps
    ref_dir, cut_dir = tmp_path / "ref", tmp_path / "cut"
    kw = {"env": _env(), "stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}
    ref = subprocess.Popen(_cmd(str(case), "--out", str(ref_dir)), **kw)
    cut = subprocess.Popen(_cmd(str(case), "--out", str(cut_dir)), **kw)
    try:
        deadline = time.monotonic() + 240
        while True:
            got = _progress(cut_dir / "run.h5")
            if got is not None and 2 * 20 <= got[0] < n_steps:
                break
            assert cut.poll() is None, "run ended before it could be interrupted"
            assert time.monotonic() < deadline, "no partial run file appeared"
            time.sleep(0.005)
        cut.send_signal(signal.SIGTERM)
        _, cut_err = cut.communicate(timeout=120)
        part = io.read_run(cut_dir / "run.h5") if cut.returncode == 130 else None
        partial_csv = (io.read_curve_csv(cut_dir / "stress_strain.csv")
                       if cut.returncode == 130 else None)
        res = subprocess.run(_cmd("--restart", str(cut_dir / "run.h5")), timeout=240, **kw)
        _, ref_err = ref.communicate(timeout=240)
    finally:
        for p in (ref, cut):
            if p.poll() is None:
                p.kill()
    return {"n_steps": n_steps, "ref_dir": ref_dir, "cut_dir": cut_dir, "cut": cut,
            "cut_err": cut_err, "part": part, "partial_csv": partial_csv, "res": res,
            "ref": ref, "ref_err": ref_err}


def test_sigterm_then_restart_is_bit_for_bit(runs):
    n_steps, ref_dir, cut_dir = runs["n_steps"], runs["ref_dir"], runs["cut_dir"]
    err = runs["cut_err"]
    assert runs["cut"].returncode == 130, err
    assert "interrupted" in err and "--restart" in err and "Traceback" not in err

    # the interrupted run left a valid file with a partial curve that matches its state
    part = runs["part"]
    step = int(part["restart"]["step"])
    assert 0 < step < n_steps
    assert len(part["curve"]["time_s"]) == step // 20
    np.testing.assert_array_equal(runs["partial_csv"]["axial_stress_MPa"],
                                  part["curve"]["axial_stress_MPa"])
    # same inputs, same numbers: the two processes agree bit for bit up to the interruption
    ref_curve = io.read_run(ref_dir / "run.h5")["curve"]
    for k in io.CURVE_COLUMNS:
        assert _bits(part["curve"][k]) == _bits(ref_curve[k][: step // 20]), k

    res = runs["res"]
    assert res.returncode == 0, res.stderr
    assert f"continued {cut_dir / 'run.h5'} from step {step} to step {n_steps}" in res.stdout
    assert runs["ref"].returncode == 0, runs["ref_err"]

    # bit for bit: the curve CSV (byte-identical file) and every restart array
    csv = "stress_strain.csv"
    assert (cut_dir / csv).read_bytes() == (ref_dir / csv).read_bytes()
    a, b = io.read_run(ref_dir / "run.h5"), io.read_run(cut_dir / "run.h5")
    assert int(a["restart"]["step"]) == n_steps
    assert a["restart"].keys() == b["restart"].keys()
    for k in a["restart"]:
        assert _bits(a["restart"][k]) == _bits(b["restart"][k]), k
    for k in io.CURVE_COLUMNS:
        assert _bits(a["curve"][k]) == _bits(b["curve"][k]), k
    assert a["restart"]["u"].dtype == np.float64
    last_a, last_b = a["snapshots"][-1], b["snapshots"][-1]
    assert last_a["step"] == last_b["step"] == n_steps
    for k in ("positions", "stress", "damage", "plastic_strain", "fail_mode"):
        assert _bits(last_a[k]) == _bits(last_b[k]), k


def test_restart_of_a_complete_run_is_refused(runs, capsys):
    rc = cli.main(["run", "--restart", str(runs["ref_dir"] / "run.h5")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "the run is complete" in err[0]
