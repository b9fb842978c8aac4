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

SI units inside (m, Pa, kg, s; tension positive); mm / MPa / GPa / degrees at the case-file and
output boundary (curves compression positive).
"""

__version__ = "0.1.0"

from rocksph_jax.case.config import Setup, build, case_to_toml, load_case
from rocksph_jax.case.scenes import Flaw, Specimen, make_particles
from rocksph_jax.run.chunks import SimulationError, run_chunked
from rocksph_jax.run.records import record_to_curve
from rocksph_jax.sph.integrate import Record, initial_state, simulate, step
from rocksph_jax.sph.materials.point import material_point, uniaxial_plane_strain_point
from rocksph_jax.sph.neighbours import NeighbourList
from rocksph_jax.sph.state import Model, Params, State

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
    "run_chunked",
    "record_to_curve",
    "SimulationError",
    "material_point",
    "uniaxial_plane_strain_point",
]
