"""rocksph_jax: differentiable 2D plane-strain SPH for uniaxial compression of flawed rock.

Drucker-Prager plasticity with cohesion softening (shear) + Grady-Kipp tensile damage, with
artificial viscosity, artificial stress, XSPH and rigid loading platens (penalty contact with
Coulomb friction). The whole step is one jittable `lax.scan` (`simulate`), differentiable with
respect to every entry of `Params`.

Typical use::

    from rocksph_jax import load_case, build, initial_state, simulate
    setup = build(load_case(None, ["specimen.dx_mm=2"]))
    state = initial_state(setup.model, setup.params, setup.particles.X0,
                          setup.particles.edge_weight)
    final, record = simulate(setup.model, setup.params, state, setup.n_steps)

`rocksph_jax.jit` is `jax.jit` with the solver's XLA options (sums may be reordered: 1.1-1.7 x
faster on a CPU; `rocksph_jax.sph.compile_options`); the command line compiles with it.

SI units inside (m, Pa, kg, s; tension positive); mm / MPa / GPa / degrees at the case-file and
output boundary (curves compression positive).
"""

__version__ = "0.1.0"

# The public names, imported on first use (PEP 562): `import rocksph_jax` and the command
# line's start-up (`rocksph --help`, `--version`) load no JAX; the command line sets JAX's
# logging before JAX loads.
_PUBLIC: dict[str, str] = {
    "Setup": "rocksph_jax.case.config", "build": "rocksph_jax.case.config",
    "case_to_toml": "rocksph_jax.case.config", "load_case": "rocksph_jax.case.config",
    "Flaw": "rocksph_jax.case.scenes", "Specimen": "rocksph_jax.case.scenes",
    "make_particles": "rocksph_jax.case.scenes",
    "SimulationError": "rocksph_jax.run.chunks", "run_chunked": "rocksph_jax.run.chunks",
    "record_to_curve": "rocksph_jax.run.records",
    "Record": "rocksph_jax.sph.integrate", "initial_state": "rocksph_jax.sph.integrate",
    "simulate": "rocksph_jax.sph.integrate", "step": "rocksph_jax.sph.integrate",
    "material_point": "rocksph_jax.sph.materials.point",
    "uniaxial_plane_strain_point": "rocksph_jax.sph.materials.point",
    "NeighbourList": "rocksph_jax.sph.neighbours",
    "Model": "rocksph_jax.sph.state", "Params": "rocksph_jax.sph.state",
    "State": "rocksph_jax.sph.state",
    "jit": "rocksph_jax.sph.compile_options",
}


def __getattr__(name: str):
    if name in _PUBLIC:
        import importlib

        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'rocksph_jax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))


__all__ = [
    "__version__",
    "Model",
    "Params",
    "State",
    "NeighbourList",
    "Record",
    "Setup",
    "Flaw",
    "Specimen",
    "make_particles",
    "load_case",
    "build",
    "case_to_toml",
    "initial_state",
    "step",
    "simulate",
    "jit",
    "run_chunked",
    "record_to_curve",
    "SimulationError",
    "material_point",
    "uniaxial_plane_strain_point",
]
