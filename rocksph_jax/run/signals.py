"""What a run shows and hears on the host: the progress bar, and SIGINT / SIGTERM noted so that
the chunk loop (`rocksph_jax.run.chunks.chunk_loop`) stops at the end of the chunk in flight."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time

__all__ = ["Interrupted", "interrupts", "defer_signals", "Progress"]


class Interrupted(RuntimeError):
    """SIGINT / SIGTERM during a run; the run file holds everything done before it.
    `run_file` and `step` (the last completed step saved there) are set once it is saved."""

    def __init__(self, message: str, *, run_file=None, step: int | None = None):
        super().__init__(message)
        self.run_file, self.step = run_file, step


_SIGNALS = (signal.SIGTERM, signal.SIGINT)
_PENDING: list[dict] = []  # the pending-signal note of the outermost active `interrupts()`


def _interrupt_handler(pending: dict):
    """SIGTERM / SIGINT handler: the first signal is noted and the loop stops at the end of the
    chunk in flight (that chunk handed to `on_chunk` first); a second one stops at once.
    Raising from the handler itself is not safe: a signal that lands in a weakref or __del__
    callback has its exception swallowed by Python, and the run would go on."""

    def handler(signum, frame):  # noqa: ARG001
        if pending.get("signal") is not None:
            raise Interrupted(f"signal {signum} (second)")
        pending["signal"] = signum

    return handler


@contextlib.contextmanager
def interrupts():
    """Note SIGINT / SIGTERM while the block runs (main thread only) and restore the handlers
    after it; nested blocks share the outermost note. Yields the note, {"signal": int | None}."""
    if _PENDING:
        yield _PENDING[-1]
        return
    pending: dict = {"signal": None}
    main = threading.current_thread() is threading.main_thread()
    old = {s: signal.signal(s, _interrupt_handler(pending)) for s in _SIGNALS} if main else {}
    _PENDING.append(pending)
    try:
        yield pending
    finally:
        _PENDING.pop()
        for s, h in old.items():
            signal.signal(s, h)


def _ignore_signal(signum, frame):  # noqa: ARG001
    """While an interrupted run's file is being saved: ignore a second Ctrl-C / SIGTERM."""


def defer_signals() -> None:
    """Ignore SIGINT / SIGTERM until the enclosing `interrupts()` block ends (saving a file)."""
    if _PENDING and threading.current_thread() is threading.main_thread():
        for s in _SIGNALS:
            signal.signal(s, _ignore_signal)


class Progress:
    """Progress on stderr (silent when disabled): on a terminal a one-line bar redrawn in
    place; otherwise (a log file, a SLURM job) a plain line at most every `every_s` seconds
    and at the end. The ETA comes from the steady step rate, measured from the first update on
    (the first chunk carries the compile), so it is "--" until a second update."""

    def __init__(self, total: int, label: str = "run", enabled: bool = True,
                 every_s: float = 30.0):
        self.total, self.label, self.enabled, self.every_s = total, label, enabled, every_s
        self.t0 = time.perf_counter()
        self.first: tuple[float, int] | None = None  # (time, steps) at the first update
        self.last_line = -float("inf")
        self.open = False
        self.tty = bool(getattr(sys.stderr, "isatty", lambda: False)())

    def eta_s(self, done: int, now: float) -> float:
        """Seconds left at the steady rate since the first update (nan before a second)."""
        if self.first is None or done <= self.first[1]:
            return float("nan")
        rate = (done - self.first[1]) / max(now - self.first[0], 1e-9)
        return (self.total - done) / rate

    def update(self, done: int, extra: str = "") -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        eta = self.eta_s(done, now)
        if self.first is None:
            self.first = (now, done)
        frac = done / max(self.total, 1)
        el = now - self.t0
        eta_text = "--" if eta != eta else f"{eta:.0f}s"
        finished = done >= self.total
        if self.tty:
            bar = "#" * int(30 * frac)
            sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}%  {el:6.1f}s "
                             f"elapsed  ETA {eta_text:>6} {extra}")
            self.open = not finished
            if finished:
                sys.stderr.write("\n")
        elif finished or now - self.last_line >= self.every_s:
            sys.stderr.write(f"{self.label}: step {done} of {self.total} ({100 * frac:.1f} %), "
                             f"{el:.0f}s elapsed, ETA {eta_text} {extra}".rstrip() + "\n")
            self.last_line = now
        sys.stderr.flush()

    def close(self) -> None:
        """End an unfinished bar's line (so a following message starts on its own line)."""
        if self.enabled and self.open:
            sys.stderr.write("\n")
            sys.stderr.flush()
            self.open = False
