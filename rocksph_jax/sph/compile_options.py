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

Off: `ROCKSPH_REASSOCIATE=off` (also `0`, `false`, `no`) in the environment before
`rocksph_jax` is imported (the command line reads it at start-up). On a GPU the options are
ignored (they are XLA:CPU's).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import jax

__all__ = ["REASSOCIATE", "compiler_options", "describe", "jit"]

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


def compiler_options() -> dict[str, bool] | None:
    """The options `jit` passes to XLA: `REASSOCIATE`, or None when `ROCKSPH_REASSOCIATE` is
    off."""
    if os.environ.get("ROCKSPH_REASSOCIATE", "on").strip().lower() in _OFF:
        return None
    return dict(REASSOCIATE)


def describe() -> str:
    """"reassociate" or "strict" (IEEE order): what a run's provenance records."""
    return "strict" if compiler_options() is None else "reassociate"


def jit(fun: Callable, **kwargs: Any) -> Any:
    """`jax.jit(fun, **kwargs)` compiled with `compiler_options()` (read now, at wrapping).

    For top-level programs only (JAX takes compiler options on the outermost jit): the run's
    chunk function, the calibration's curve and Jacobian, not a function called inside another
    jit (the material-point drivers stay plain `jax.jit`)."""
    return jax.jit(fun, compiler_options=compiler_options(), **kwargs)
