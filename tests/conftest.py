"""Session-wide JAX configuration: float64 available (tests choose dtypes explicitly)."""

import jax

jax.config.update("jax_enable_x64", True)
