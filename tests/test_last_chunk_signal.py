"""A signal noted during a run's last chunk does not mark the finished run as interrupted; one
noted earlier stops the run at the end of that chunk."""

import os
import signal

import pytest

from rocksph_jax.run import chunks
from rocksph_jax.run.signals import Interrupted
from rocksph_jax.sph import integrate
from tests import _sph


def _run(signal_at_chunk: int):
    s = _sph.elastic_twin(2.0, "float64")
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    seen = []

    def on_chunk(model, state, rec):
        seen.append(int(state.step))
        if len(seen) == signal_at_chunk:
            os.kill(os.getpid(), signal.SIGTERM)

    out = chunks.run_chunked(s.model, s.params, st, 300, chunk_steps=100, progress=False,
                             on_chunk=on_chunk)
    return out, seen


def test_signal_in_the_last_chunk_finishes_the_run():
    out, seen = _run(signal_at_chunk=3)
    assert seen == [100, 200, 300] and int(out.state.step) == 300


def test_signal_in_an_earlier_chunk_stops_after_it():
    with pytest.raises(Interrupted):
        _run(signal_at_chunk=1)
