"""rocksph_jax.run."""
