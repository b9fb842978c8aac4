"""rocksph_jax.report."""
