"""rocksph_jax.studies."""
