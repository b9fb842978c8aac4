"""rocksph_jax.case."""
