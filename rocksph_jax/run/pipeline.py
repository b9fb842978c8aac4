"""Case in, files out: run a resolved case and write every output a user expects.

`run_case(setup, out_dir)` writes, in `out_dir`:

* `case.toml` the fully resolved case (every default filled in), before anything runs;
* `run.h5` config, parameters, curve, snapshots, restart state, provenance; saved
  atomically (the first time whole, then the curve and restart replaced and the new snapshots
  appended) every `save_interval()` seconds (30 s, `$ROCKSPH_SAVE_EVERY_S`, or the
  `save_every_s` argument; 0 = every chunk), on a guard failure (the last good state) and on
  SIGINT / SIGTERM (the last completed chunk), so a failed or interrupted run leaves a valid
  file that `resume_run` continues; `stress_strain.csv` is written with it in the last two cases;
* `stress_strain.csv` (compression positive, MPa; `#` header with units and parameters);
* figures: stress-strain curve, final particle state by failure mechanism, the paper's Table 2
  panels, quasi-static diagnostics and a crack-growth animation.

`resume_run(run_file, out_dir)` continues a run from its restart state bit-for-bit.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path

from rocksph_jax import io
from rocksph_jax.case import config
from rocksph_jax.report import figures as plotting
from rocksph_jax.report.metrics import curve_summary, run_summary
from rocksph_jax.run import chunks, records, signals
from rocksph_jax.run.signals import Interrupted
from rocksph_jax.sph.integrate import initial_state

__all__ = [
    "RunSummary",
    "run_case",
    "resume_run",
    "run_file_case",
    "save_interval",
    "Interrupted",
    "SAVE_EVERY_S",
    "SAVE_EVERY_ENV",
]


@dataclasses.dataclass
class RunSummary:
    out_dir: Path
    summary: dict
    curve: dict
    wall_s: float
    n_particles: int
    n_steps: int  # steps run by this call
    files: list[Path]
    n_steps_before: int = 0  # steps already done (a resumed run)


SAVE_EVERY_S = 30.0  # the run file is rewritten at most this often (and on stop / failure)
SAVE_EVERY_ENV = "ROCKSPH_SAVE_EVERY_S"  # environment override of SAVE_EVERY_S (seconds)


def save_interval(save_every_s: float | None = None) -> float:
    """Seconds between run-file rewrites: the argument, else $ROCKSPH_SAVE_EVERY_S, else
    SAVE_EVERY_S. 0 rewrites the file after every chunk."""
    if save_every_s is None:
        text = os.environ.get(SAVE_EVERY_ENV)
        if text is None or not text.strip():
            return SAVE_EVERY_S
        try:
            save_every_s = float(text)
        except ValueError:
            raise ValueError(f"{SAVE_EVERY_ENV} = {text!r} is not a number: allowed [0, inf) "
                             "seconds") from None
        field = SAVE_EVERY_ENV
    else:
        field = "save_every_s"
    if not (save_every_s >= 0 and math.isfinite(save_every_s)):
        raise ValueError(f"{field} = {save_every_s!r} is out of range: allowed [0, inf) seconds")
    return float(save_every_s)


def _execute(setup, state, out_dir, prior_curve, prior_snaps, n_steps, progress, snaps,
             save_every_s=None, figures=True, steps_before=0):
    save_every = save_interval(save_every_s)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_file = out_dir / "run.h5"
    csv_file = out_dir / "stress_strain.csv"
    meta = records.run_meta(setup)
    every = setup.model.record_every
    snap_every = None if snaps <= 0 else max(every, (setup.n_steps // snaps) // every * every)
    # `done` = (records, model, state, snapshots) of the last completed chunk, replaced by ONE
    # assignment, so a signal between two statements never pairs a curve with another state.
    # "in_file": the snapshots this process has written to run.h5 (None: not written yet), so
    # a later save appends only the new ones.
    collected = {"done": ((), setup.model, state, tuple(prior_snaps)), "saved": time.time(),
                 "in_file": None}

    def curve_so_far(model, recs):
        parts = [prior_curve] if prior_curve is not None else []
        return records.concat_curves(parts + [records.record_to_curve(model, r) for r in recs])

    def save(recs, model, st, snapshots, csv=False, curve=None):
        snapshots = tuple(snapshots)
        known = collected["in_file"]
        same = known is not None and len(known) <= len(snapshots) and all(
            a is b for a, b in zip(known, snapshots[:len(known)], strict=True))
        curve = curve_so_far(model, recs) if curve is None else curve
        records.write_run_files(out_dir, meta, curve, snapshots, model, st, csv=csv,
                                written=len(known) if same else None)
        collected["saved"], collected["in_file"] = time.time(), snapshots

    def on_chunk(model, st, rec):
        recs, _, _, snapshots = collected["done"]
        if snap_every and int(st.step) % snap_every < setup.chunk_steps:
            snapshots = (*snapshots, records.snapshot_of(st, setup.params))
        collected["done"] = ((*recs, rec), model, st, snapshots)
        if time.time() - collected["saved"] >= save_every:
            save(*collected["done"])

    def on_failure(model, st, _good):
        recs, _, _, snapshots = collected["done"]
        save(recs, model, st, (*snapshots, records.snapshot_of(st, setup.params)), csv=True)

    # SIGINT / SIGTERM: the chunk loop stops at the end of the chunk in flight (`Interrupted`);
    # the run file is then saved with a second signal ignored, and the handlers restored
    with signals.interrupts():
        try:
            out = chunks.run_chunked(
                setup.model,
                setup.params,
                state,
                n_steps,
                chunk_steps=setup.chunk_steps,
                progress=progress,
                label=setup.case["meta"]["name"],
                on_chunk=on_chunk,
                on_failure=on_failure,
            )
            curve = curve_so_far(out.model, collected["done"][0])
            snapshots = list(collected["done"][3])
            if not snapshots or snapshots[-1]["step"] != int(out.state.step):
                snapshots.append(records.snapshot_of(out.state, setup.params))
            save(collected["done"][0], out.model, out.state, snapshots, csv=True, curve=curve)
        except (Interrupted, KeyboardInterrupt) as err:
            signals.defer_signals()
            save(*collected["done"], csv=True)
            step = int(collected["done"][2].step)
            why = str(err) or "keyboard interrupt"
            raise Interrupted(f"{why} at step {step} of {setup.n_steps}; {run_file} holds the "
                              f"run up to step {step}", run_file=run_file, step=step) from err
    files = [run_file, csv_file, out_dir / "case.toml", out_dir / "summary.json"]
    if figures:
        files += plotting.plot_run(io.read_run(run_file), out_dir)
    return RunSummary(
        out_dir,
        {**curve_summary(curve), **run_summary(curve, snapshots)},
        curve,
        out.wall_s,
        state.n,
        n_steps,
        files,
        steps_before,
    )



def run_case(
    setup: config.Setup,
    out_dir: str | Path,
    *,
    progress: bool = True,
    snapshots: int = 12,
    save_every_s: float | None = None,
    figures: bool = True,
) -> RunSummary:
    """Run a built case from rest and write all outputs to `out_dir`.

    The run file is rewritten every `save_every_s` seconds (default: `save_interval()`), on a
    guard failure (last good state) and on SIGINT / SIGTERM (last completed chunk; then
    `Interrupted` is raised). `figures=False` writes the data files only.
    """
    save_interval(save_every_s)  # refuse a bad interval before anything runs
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    records.write_case(out_dir, setup.case)
    state = initial_state(
        setup.model, setup.params, setup.particles.X0, setup.particles.edge_weight,
        seed=setup.seed,
    )
    return _execute(setup, state, out_dir, None, [], setup.n_steps, progress, snapshots,
                    save_every_s, figures)


def run_file_case(run_file: str | Path) -> dict:
    """The resolved case stored in a run file (validated), without reading the arrays."""
    raw = io.read_run_case(run_file)
    try:
        return config.resolve_case(raw)
    except ValueError as err:
        raise ValueError(f"{run_file}: stored case: {err}") from None


def resume_run(
    run_file: str | Path,
    out_dir: str | Path | None = None,
    *,
    progress: bool = True,
    snapshots: int = 12,
    save_every_s: float | None = None,
    figures: bool = True,
) -> RunSummary:
    """Continue a run from the restart state in `run_file` to its case's final strain.

    Bit-for-bit: the continued run gives the same curve and state as an uninterrupted one (the
    chunk boundaries and the neighbour capacities are those of the original run). A float64
    case needs 64-bit JAX enabled before the call (the CLI does it).
    """
    save_interval(save_every_s)
    run = io.read_run(run_file)
    restart = run["restart"]
    if restart is None:
        raise ValueError(f"{run_file}: the run file has no /restart group (written without a "
                         "restart state): allowed a run.h5 written by `rocksph run`")
    try:
        setup = config.build(run["meta"]["case"])
    except ValueError as err:
        raise ValueError(f"{run_file}: stored case: {err}") from None
    for key in ("model_neighbour_capacity", "model_cell_capacity", "step"):
        if key not in restart:
            raise ValueError(f"{run_file}: restart data lacks '{key}'")
    done = int(restart["step"])
    if done >= setup.n_steps:
        raise ValueError(f"{run_file}: the run is complete ({done} of {setup.n_steps} steps); "
                         "allowed: a run file of an unfinished run")
    model = records.model_from_restart(setup.model, restart)
    setup = dataclasses.replace(setup, model=model)
    template = initial_state(model, setup.params, setup.particles.X0, setup.particles.edge_weight,
                             seed=setup.seed)
    try:
        state = records.state_from_arrays(template, restart)
    except ValueError as err:
        raise ValueError(f"{run_file}: {err} (the run file does not match its case)") from None
    out_dir = Path(out_dir) if out_dir is not None else Path(run_file).parent
    out_dir.mkdir(parents=True, exist_ok=True)
    records.write_case(out_dir, setup.case)
    return _execute(
        setup,
        state,
        out_dir,
        run["curve"],
        run["snapshots"],
        setup.n_steps - done,
        progress,
        snapshots,
        save_every_s,
        figures,
        done,
    )
