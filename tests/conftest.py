"""Session-wide JAX configuration: float64 available (tests choose dtypes explicitly); the
command line's persistent compilation cache off (tests that call `cli.main` in-process must not
write to the user's cache; tests/test_compile_cache.py turns it on in a temporary folder)."""

import os

import jax

os.environ.setdefault("ROCKSPH_COMPILE_CACHE", "off")
jax.config.update("jax_enable_x64", True)
