"""Make the SYNTHETIC 45 deg curve shipped in calibration/data (and the tiny calibration scene).

    python -m calibration.make_synthetic [--out calibration/data/synthetic_45deg_curve.csv]

The curve is NOT a measurement: it is this solver's own output at stated parameters, on a small
CPU-friendly twin of the 45 deg single-flaw case (examples/single_flaw_45deg.toml with the
`TINY_SETS` overrides: 10 x 20 mm specimen, dx 1.25 mm (126 particles), one 5 x 1.25 mm flaw at
45 deg, platen 2 m/s, to 0.8 % axial strain, float64, smooth switches of sharpness 30), plus
Gaussian noise of `NOISE_MPA` (seeded). The file's '#' header says all of this, including the
command. Calibrating it with the same overrides is a twin experiment (docs/calibration.md);
`--print-sets` prints the overrides as `--set` options for `rocksph calibrate`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

__all__ = ["TINY_SETS", "TRUTH", "NOISE_MPA", "SEED", "EXAMPLE", "tiny_setup", "synthetic_curve",
           "write_synthetic"]

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "single_flaw_45deg.toml"
DEFAULT_OUT = Path(__file__).resolve().parent / "data" / "synthetic_45deg_curve.csv"
TINY_SETS: tuple[str, ...] = (
    "specimen.width_mm=10", "specimen.height_mm=20", "specimen.dx_mm=1.25",
    "flaws.0.length_mm=5", "flaws.0.width_mm=1.25", "flaws.0.centre_mm=[5.0,10.0]",
    "loading.platen_speed_m_s=2.0", "loading.final_strain=0.008",
    'numerics.dtype="float64"', "numerics.record_every=10", "model.sharpness=30",
)
# The parameters of the synthetic curve (case units): the project defaults (docs/defaults.md).
TRUTH: dict[str, float] = {"cohesion_MPa": 15.0, "softening_threshold": 0.003,
                           "weibull_log10_k": 29.0, "weibull_m": 9.0}
NOISE_MPA = 0.1
SEED = 0


def tiny_setup(*extra: str):
    """`config.Setup` of the tiny 45 deg scene (needs 64-bit JAX: float64)."""
    from rocksph_jax.case import config

    return config.build(config.load_case(EXAMPLE, [*TINY_SETS, *extra]))


def synthetic_curve(noise_mpa: float = NOISE_MPA, seed: int = SEED, *extra: str
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(strain fraction, noisy stress MPa, clean stress MPa) at every record of the tiny run."""

    from rocksph_jax.run import records
    from rocksph_jax.sph import integrate
    from rocksph_jax.sph.compile_options import jit

    s = tiny_setup(*extra)
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    run = jit(integrate.simulate, static_argnums=(0, 3))
    _, rec = run(s.model, s.params, st, s.n_steps)
    c = records.record_to_curve(s.model, rec)
    e, clean = c["axial_strain"], c["axial_stress_MPa"]
    noisy = clean + noise_mpa * np.random.default_rng(seed).standard_normal(clean.shape)
    return e, np.maximum(noisy, 0.0), clean


def write_synthetic(path: str | Path = DEFAULT_OUT, noise_mpa: float = NOISE_MPA,
                    seed: int = SEED) -> Path:
    """Write the synthetic curve CSV (atomically) with its provenance header."""
    import jax

    import rocksph_jax
    from rocksph_jax.io import atomic_path

    e, s, _ = synthetic_curve(noise_mpa, seed)
    truth = ", ".join(f"{k} = {v:g}" for k, v in TRUTH.items())
    lines = [
        "# SYNTHETIC stress-strain curve -- NOT experimental data.",
        "# Made by the rocksph_jax solver itself (calibration/make_synthetic.py) for twin",
        "# experiments: calibrating it must give back the parameters below.",
        f"# case: examples/single_flaw_45deg.toml with --set {' --set '.join(TINY_SETS)}",
        "#   (10 x 20 mm twin of the 45 deg case, 126 particles, platen 2 m/s, smooth model)",
        f"# parameters: {truth} (all other keys: project defaults, docs/defaults.md)",
        f"# noise: Gaussian, standard deviation {noise_mpa:g} MPa, numpy default_rng(seed={seed}),"
        " clipped at 0",
        "# command: python -m calibration.make_synthetic",
        f"# solver: rocksph_jax {rocksph_jax.__version__}, jax {jax.__version__}",
        "# columns: axial strain (fraction), axial stress (MPa); compression positive",
        "axial_strain,axial_stress_MPa",
    ]
    lines += [f"{float(a)!r},{float(b)!r}"
              for a, b in zip(np.round(e, 10), np.round(s, 6), strict=True)]
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=str(DEFAULT_OUT), help="CSV to write")
    p.add_argument("--noise-mpa", type=float, default=NOISE_MPA, help="noise std (MPa)")
    p.add_argument("--seed", type=int, default=SEED)
    p.add_argument("--print-sets", action="store_true",
                   help="print the tiny scene as --set arguments and exit")
    args = p.parse_args(argv)
    if args.print_sets:
        print(" ".join(f"--set '{s}'" for s in TINY_SETS))
        return 0
    import jax

    jax.config.update("jax_enable_x64", True)
    print(write_synthetic(args.out, args.noise_mpa, args.seed))
    return 0


if __name__ == "__main__":
    sys.exit(main())
