"""How the solver's programs are compiled: `jit`, `jax.jit` with the project's XLA options.

XLA:CPU compiles floating-point arithmetic in strict IEEE order by default, so a sum over a
neighbour row (the pair passes' reductions over K slots) is one serial chain of adds that the
compiler may neither vectorise nor split. `REASSOCIATE` allows it to reorder and contract
(fused multiply-add) such arithmetic, and nothing else: NaN and infinity semantics, exact
division and the library functions (exp, log, pow, sqrt) stay as they are, so every guard
that tests for a non-finite value still sees one. What changes is round-off: sums are taken in
another order, so a float32 curve differs from the strict one by float32 round-off (which the
post-peak fragmentation of a specimen amplifies, as any change of summation order does; in
float64 the two agree to round-off). Measured in docs/performance.md ("Speed IX").

Off: `ROCKSPH_REASSOCIATE=off` (also `0`, `false`, `no`) in the environment before the solver
is imported (read once, then; `rocksph --strict-math` sets it at start-up). On a GPU the options are
ignored (they are XLA:CPU's).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import jax

__all__ = ["REASSOCIATE", "compiler_options", "describe", "from_environment", "jit"]

_OFF = {"0", "off", "false", "no"}

# LLVM fast-math minus everything that is not reordering: the honour flags keep NaN / inf
# semantics, IEEE division and the exact library functions.
REASSOCIATE: dict[str, bool] = {
    "xla_cpu_enable_fast_math": True,
    "xla_cpu_fast_math_honor_nans": True,
    "xla_cpu_fast_math_honor_infs": True,
    "xla_cpu_fast_math_honor_division": True,
    "xla_cpu_fast_math_honor_functions": True,
}


def from_environment() -> bool:
    """Whether `ROCKSPH_REASSOCIATE` asks for reassociation (unset: yes)."""
    return os.environ.get("ROCKSPH_REASSOCIATE", "on").strip().lower() not in _OFF


# Read once, when the solver is first imported: the programs wrapped at import (the chunk
# loop's, the calibration's) and the provenance that `describe` writes agree by construction.
_REASSOCIATE_ON = from_environment()


def compiler_options() -> dict[str, bool] | None:
    """The options `jit` passes to XLA: `REASSOCIATE`, or None when `ROCKSPH_REASSOCIATE` was
    off at import."""
    return dict(REASSOCIATE) if _REASSOCIATE_ON else None


def describe() -> str:
    """"reassociate" or "strict" (IEEE order): what a run's provenance records."""
    return "reassociate" if _REASSOCIATE_ON else "strict"


def jit(fun: Callable, **kwargs: Any) -> Any:
    """`jax.jit(fun, **kwargs)` compiled with `compiler_options()`.

    For top-level programs only (JAX takes compiler options on the outermost jit): the run's
    chunk function, the calibration's curve and Jacobian, not a function called inside another
    jit (the material-point drivers stay plain `jax.jit`)."""
    return jax.jit(fun, compiler_options=compiler_options(), **kwargs)
