"""The progress report: ETA from the steady rate (the first chunk's compile excluded), plain
lines when stderr is not a terminal."""

import io
import sys

from rocksph_jax.run import signals


def test_eta_ignores_the_first_chunk(monkeypatch):
    clock = iter([0.0, 50.0, 60.0, 70.0])  # t0; chunk 1 ends after a 50 s compile; then 10 s each
    monkeypatch.setattr(signals.time, "perf_counter", lambda: next(clock))
    buf = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buf)
    bar = signals.Progress(400, "t", every_s=0.0)
    bar.update(100, "x")  # first update: no rate yet
    assert "ETA --" in buf.getvalue()
    bar.update(200)  # 100 steps in 10 s: 200 left -> 20 s (not 100 s, as total time would say)
    assert buf.getvalue().splitlines()[-1].split("ETA ")[1].startswith("20s")


def test_plain_lines_when_not_a_terminal(monkeypatch):
    buf = io.StringIO()  # isatty() is False
    monkeypatch.setattr(sys, "stderr", buf)
    bar = signals.Progress(300, "run", every_s=1e9)
    for done in (100, 200, 300):
        bar.update(done, "stress 1.00 MPa")
    text = buf.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == 2  # the first update and the end; the middle one was within every_s
    assert lines[-1].startswith("run: step 300 of 300 (100.0 %)") and "MPa" in lines[-1]
