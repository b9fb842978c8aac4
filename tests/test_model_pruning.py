""""Model only what a scene requires": physics switched off in `Model` is absent from the
compiled step, and the elastic-only model equals the full model with failure disabled by
parameters (cohesion far above any stress, vanishing Weibull k)."""

import jax
import numpy as np
import pytest

from rocksph_jax.run import chunks, records
from rocksph_jax.sph import integrate
from tests import _sph

ELASTIC = ["model.plasticity=false", "model.damage=false"]
TINY = ["specimen.width_mm=10", "specimen.height_mm=20", "specimen.dx_mm=2", "flaws=[]",
        'numerics.dtype="float64"', "loading.final_strain=0.002"]


def _lowered(*sets):
    s = _sph.setup(None, *TINY, *sets)
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    lowered = jax.jit(integrate.step, static_argnums=0).lower(s.model, s.params, st)
    return lowered.as_text(debug_info=True)


@pytest.mark.parametrize(
    "sets, absent",
    [
        (ELASTIC, ["return_factors", "damage_cbrt_rate", "weaken"]),
        (["model.damage=false"], ["damage_cbrt_rate", "weaken"]),
        (["model.plasticity=false"], ["return_factors"]),
        (["model.artificial_stress=false"], ["artificial_stress_tensor"]),
        (["model.xsph=false"], ["xsph_pair_terms"]),
        (["model.friction=false"], ["_friction"]),
    ],
)
def test_switched_off_physics_is_not_compiled(sets, absent):
    full = _lowered()
    pruned = _lowered(*sets)
    for name in absent:  # debug locations carry the traced Python function names
        marker = f'loc("{name}"'
        assert marker in full, name  # the marker is a real one...
        assert marker not in pruned, name  # ...and the switched-off model does not trace it


def _curve(*sets):
    s = _sph.setup(None, *TINY, *sets)
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    out = chunks.run_chunked(s.model, s.params, st, s.n_steps, chunk_steps=s.n_steps,
                             progress=False)
    return records.record_to_curve(out.model, out.records)["axial_stress_MPa"]


def test_elastic_model_equals_full_model_with_failure_disabled_by_parameters():
    elastic = _curve(*ELASTIC)
    full = _curve("material.cohesion_MPa=1000", "material.residual_cohesion_MPa=1000",
                  "material.weibull_log10_k=0")
    np.testing.assert_allclose(full, elastic, rtol=1e-9, atol=1e-9 * elastic.max())
