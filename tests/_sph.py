"""Shared small scenes for the SPH tests (CPU-sized; shapes reused to limit compiles)."""

from __future__ import annotations

from pathlib import Path

from rocksph_jax.case import config

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def setup(case: str | None = None, *sets: str):
    """Build a Setup from an example file name (or the default case) with --set overrides."""
    path = None if case is None else EXAMPLES / case
    return config.build(config.load_case(path, list(sets)))


def elastic_twin(dx_mm: float = 1.0, dtype: str = "float64", *extra: str):
    """20 x 40 mm twin of examples/intact_elastic_frictionless.toml (same physics)."""
    return setup(
        "intact_elastic_frictionless.toml",
        "specimen.width_mm=20",
        "specimen.height_mm=40",
        f"specimen.dx_mm={dx_mm}",
        f'numerics.dtype="{dtype}"',
        *extra,
    )
