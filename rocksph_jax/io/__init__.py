"""rocksph_jax.io."""
