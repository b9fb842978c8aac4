"""The README's "Reading the outputs" snippets run as written on a small run's folder."""

import os
import re
import sys
from pathlib import Path

import pytest

from rocksph_jax import cli

ROOT = Path(__file__).resolve().parents[1]
SMALL = ["--set", "specimen.width_mm=20", "--set", "specimen.height_mm=40", "--set",
         "specimen.dx_mm=2", "--set", "loading.final_strain=0.004", "--set",
         "flaws=[{length_mm = 6.0, width_mm = 2.0, angle_deg = 45.0, centre_mm = [10.0, 20.0]}]",
         "--snapshots", "2", "--quiet"]


def _snippets() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Reading the outputs", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("readme") / "run"
    assert cli.main(["run", *SMALL, "--out", str(out)]) == 0
    return out


def test_the_section_has_the_snippets():
    codes = _snippets()
    assert len(codes) == 4
    assert any("pd.read_csv" in c for c in codes) and any("h5py" in c for c in codes)


@pytest.mark.parametrize("index", range(4))
def test_snippet_runs(run_dir, index, capsys, monkeypatch):
    code = _snippets()[index].replace("runs/default", str(run_dir))
    # `rocksph` of this interpreter (the test may run outside an activated venv)
    monkeypatch.setenv("PATH", os.path.dirname(sys.executable) + os.pathsep + os.environ["PATH"])
    exec(compile(code, f"README snippet {index}", "exec"), {})
    assert capsys.readouterr().out.strip()  # each snippet prints what it read
