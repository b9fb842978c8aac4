"""rocksph_jax.sph."""
