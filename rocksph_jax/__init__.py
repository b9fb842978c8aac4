"""rocksph_jax: differentiable 2D plane-strain SPH for rock fracture (placeholder, filled later)."""
__version__ = "0.1.0"
