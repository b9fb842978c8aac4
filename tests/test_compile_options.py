"""The solver's XLA options reorder sums and nothing else: in float64 a run compiled with them
equals the strict-IEEE run to round-off; off by environment, recorded in a run's provenance."""

import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np

from rocksph_jax.run import records
from rocksph_jax.sph import compile_options, integrate
from tests import _scales, _sph


def test_reassociation_changes_round_off_only():
    """Default physics on a flawed 20 x 40 mm specimen at dx 2 mm, float64, fast platen, 800
    steps (failure, rebuilds): state and curve of the two compilations within 1e-10 of their
    physical scales."""
    s = _sph.setup(None, "specimen.width_mm=20", "specimen.height_mm=40", "specimen.dx_mm=2",
                   "flaws.0.length_mm=6", "flaws.0.centre_mm=[10.0,20.0]",
                   "loading.platen_speed_m_s=2.0", 'numerics.dtype="float64"')
    assert compile_options.compiler_options() == compile_options.REASSOCIATE
    runs, nums = {}, (0, 3)
    for name, fn in (("reassociate", compile_options.jit(integrate.simulate, static_argnums=nums)),
                     ("strict", jax.jit(integrate.simulate, static_argnums=nums))):
        st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
        runs[name] = fn(s.model, s.params, st, 800)
    assert int(np.sum(np.asarray(runs["strict"][0].fail_mode) > 0)) > 10  # failure happened
    _scales.assert_runs_close(runs["reassociate"], runs["strict"], s, rtol=1e-10)


def test_off_by_environment_and_recorded(monkeypatch):
    s = _sph.setup(None, "specimen.dx_mm=2")
    assert records.run_meta(s)["xla_math"] == compile_options.describe() == "reassociate"
    for word in ("off", "0", "False", " no "):
        monkeypatch.setenv("ROCKSPH_REASSOCIATE", word)
        assert not compile_options.from_environment()
    monkeypatch.setenv("ROCKSPH_REASSOCIATE", "on")
    assert compile_options.from_environment()
    # read once, at import: a fresh interpreter with the switch off compiles and records strict
    code = ("from rocksph_jax.sph import compile_options as c; "
            "print(c.describe(), c.compiler_options())")
    env = {**os.environ, "ROCKSPH_REASSOCIATE": "off", "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.split() == ["strict", "None"]
