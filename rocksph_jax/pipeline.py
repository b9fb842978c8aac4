"""Case in, files out: run a resolved case and write every output a user expects.

`run_case(setup, out_dir)` writes, in `out_dir`:

* `case.toml` the fully resolved case (every default filled in), before anything runs;
* `run.h5` config, parameters, curve, snapshots, restart state, provenance; rewritten
  atomically after every chunk, so a failed or interrupted run leaves its last good state;
* `stress_strain.csv` (compression positive, MPa; `#` header with units and parameters);
* figures: stress-strain curve, final particle state by failure mechanism, the paper's Table 2
  panels, quasi-static diagnostics and a crack-growth animation.

`resume_run(run_file, out_dir)` continues a run from its restart state bit-for-bit.
"""

from __future__ import annotations

import dataclasses
import signal
import time
from pathlib import Path

import jax
import numpy as np

from rocksph_jax import __version__, config, io, plotting, runner
from rocksph_jax.analysis import curve_summary
from rocksph_jax.integrate import initial_state
from rocksph_jax.state import Params, State

__all__ = ["RunSummary", "run_case", "resume_run", "params_dict", "Interrupted"]


class Interrupted(RuntimeError):
    """SIGINT / SIGTERM during a run; the run file holds everything done before it."""


@dataclasses.dataclass
class RunSummary:
    out_dir: Path
    summary: dict
    curve: dict
    wall_s: float
    n_particles: int
    n_steps: int
    files: list[Path]


def params_dict(params: Params) -> dict[str, float]:
    return {f.name: float(getattr(params, f.name)) for f in dataclasses.fields(Params)}


def _meta(setup: config.Setup) -> dict:
    return {
        "version": __version__,
        "jax_version": jax.__version__,
        "dtype": setup.model.dtype,
        "case": setup.case,
        "params": params_dict(setup.params),
    }


def _restart(model, state: State) -> dict[str, np.ndarray]:
    out = runner.restart_arrays(state)
    out["model_neighbour_capacity"] = np.asarray(model.neighbour_capacity)
    out["model_cell_capacity"] = np.asarray(model.cell_capacity)
    return out


def _raise_interrupt(signum, frame):  # noqa: ARG001
    raise Interrupted(f"signal {signum}")


SAVE_EVERY_S = 30.0  # the run file is rewritten at most this often (and on stop / failure)


def _execute(setup, state, out_dir, prior_curve, prior_snaps, n_steps, progress, snaps):
    out_dir.mkdir(parents=True, exist_ok=True)
    run_file = out_dir / "run.h5"
    meta = _meta(setup)
    every = setup.model.record_every
    snap_every = None if snaps <= 0 else max(every, (setup.n_steps // snaps) // every * every)
    collected = {"records": [], "snaps": list(prior_snaps), "last": None, "saved": time.time()}

    def curve_so_far(model):
        parts = [prior_curve] if prior_curve is not None else []
        parts += [runner.record_to_curve(model, r) for r in collected["records"]]
        if not parts:
            return {k: np.zeros(0) for k in io.CURVE_COLUMNS}
        return {k: np.concatenate([p[k] for p in parts]) for k in io.CURVE_COLUMNS}

    def save(model, st):
        io.write_run(run_file, meta, curve_so_far(model), collected["snaps"], _restart(model, st))
        collected["saved"] = time.time()

    def on_chunk(model, st, rec):
        collected["records"].append(rec)
        collected["last"] = (model, st)
        if snap_every and int(st.step) % snap_every < setup.chunk_steps:
            collected["snaps"].append(runner.snapshot_of(st, setup.params))
        if time.time() - collected["saved"] > SAVE_EVERY_S:
            save(model, st)

    def on_failure(model, st, _good):
        io.write_run(
            run_file,
            meta,
            curve_so_far(model),
            collected["snaps"] + [runner.snapshot_of(st, setup.params)],
            _restart(model, st),
        )

    old = {s: signal.signal(s, _raise_interrupt) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        out = runner.run_chunked(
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
    except (Interrupted, KeyboardInterrupt):
        if collected["last"] is not None:
            save(*collected["last"])
        raise
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    curve = curve_so_far(out.model)
    snapshots = collected["snaps"]
    if not snapshots or snapshots[-1]["step"] != int(out.state.step):
        snapshots.append(runner.snapshot_of(out.state, setup.params))
    io.write_run(run_file, meta, curve, snapshots, _restart(out.model, out.state))
    io.write_curve_csv(out_dir / "stress_strain.csv", curve, meta)
    onset = _damage_onset_strain(snapshots, curve)
    files = [run_file, out_dir / "stress_strain.csv", out_dir / "case.toml"]
    files += plotting.plot_run(io.read_run(run_file), out_dir)
    return RunSummary(
        out_dir,
        curve_summary(curve, damage_onset_strain=onset),
        curve,
        out.wall_s,
        state.n,
        n_steps,
        files,
    )


def _damage_onset_strain(snapshots, curve) -> float | None:
    """Strain of the first snapshot with a failed particle (an upper bound on initiation)."""
    for sn in snapshots:
        if np.any(sn["fail_mode"] > 0):
            return float(np.interp(sn["time_s"], curve["time_s"], curve["axial_strain"]))
    return None


def run_case(
    setup: config.Setup, out_dir: str | Path, *, progress: bool = True, snapshots: int = 12
) -> RunSummary:
    """Run a built case from rest and write all outputs to `out_dir`."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "case.toml").write_text(config.case_to_toml(setup.case))
    state = initial_state(
        setup.model, setup.params, setup.particles.X0, setup.particles.edge_weight
    )
    return _execute(setup, state, out_dir, None, [], setup.n_steps, progress, snapshots)


def resume_run(
    run_file: str | Path,
    out_dir: str | Path | None = None,
    *,
    progress: bool = True,
    snapshots: int = 12,
) -> RunSummary:
    """Continue a run from the restart state in `run_file` to its case's final strain."""
    run = io.read_run(run_file)
    setup = config.build(run["meta"]["case"])
    restart = run["restart"]
    model = setup.model.replace(
        neighbour_capacity=int(restart["model_neighbour_capacity"]),
        cell_capacity=int(restart["model_cell_capacity"]),
    )
    setup = dataclasses.replace(setup, model=model)
    template = initial_state(model, setup.params, setup.particles.X0, setup.particles.edge_weight)
    state = runner.state_from_arrays(template, restart)
    done = int(state.step)
    if done >= setup.n_steps:
        raise ValueError(f"{run_file}: the run is complete ({done} of {setup.n_steps} steps)")
    out_dir = Path(out_dir) if out_dir is not None else Path(run_file).parent
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "case.toml").write_text(config.case_to_toml(setup.case))
    return _execute(
        setup,
        state,
        out_dir,
        run["curve"],
        run["snapshots"],
        setup.n_steps - done,
        progress,
        snapshots,
    )
