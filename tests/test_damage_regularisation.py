"""The non-local damage strain (rocksph_jax.sph.materials.regularisation) on lattice fields.

A crack tip's strain field is singular, e ~ r^(-1/2): the particle next to the tip samples it at
r ~ dx, so the local value grows by sqrt(2) per halving of dx. Averaged over a fixed l_c it must
converge in dx. Lattices at ((i + 1/2) dx, (j + 1/2) dx), h = 1.3 dx, neighbours within 2h from
the lattice stencil; the tip at a lattice corner in the middle of a 16 x 16 mm patch. Fields are
given at the particles here (float64, set by conftest).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from rocksph_jax.sph import kernels
from rocksph_jax.sph.materials.regularisation import (
    kernel_average,
    nonlocal_strain,
    smoothing_passes,
)

L_C_M = 0.9e-3  # the recommended length (docs/failure.md)
SIZE_M = 16e-3
E_SCALE = 1e-3  # a tensile strain of the order of the rock's failure strain


@lru_cache(maxsize=4)
def _lattice(dx: float):
    """Positions (N, 2), neighbour idx and kernel w (N, K) within 2h, volumes (N,)."""
    n = round(SIZE_M / dx)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    i, j = i.ravel(), j.ravel()
    pos = np.stack([(i + 0.5) * dx, (j + 0.5) * dx], axis=1)
    h = 1.3 * dx
    reach = int(np.ceil(2 * h / dx))
    offs = [(a, b) for a in range(-reach, reach + 1) for b in range(-reach, reach + 1)
            if 0 < (a * a + b * b) * dx * dx < 4 * h * h]
    idx = np.zeros((n * n, len(offs)), np.int32)
    w = np.zeros((n * n, len(offs)))
    for k, (a, b) in enumerate(offs):
        ii, jj = i + a, j + b
        ok = (ii >= 0) & (ii < n) & (jj >= 0) & (jj < n)
        idx[:, k] = np.where(ok, ii * n + jj, 0)
        w[:, k] = np.where(ok, float(kernels.w(np.hypot(a, b) * dx, h)), 0.0)
    return pos, idx, w, np.full(n * n, dx * dx), h


def _tip_field(pos: np.ndarray) -> np.ndarray:
    r = np.hypot(pos[:, 0] - SIZE_M / 2, pos[:, 1] - SIZE_M / 2)
    return E_SCALE * np.sqrt(1e-3 / r)  # E_SCALE at 1 mm from the tip


def test_passes_follow_the_length():
    assert smoothing_passes(0.0, 1.3e-3) == 0
    assert smoothing_passes(L_C_M, 1.3e-3) == 0  # dx 1 mm: the kernel is wider than l_c
    assert smoothing_passes(L_C_M, 2.6e-3) == 0  # dx 2 mm
    assert smoothing_passes(L_C_M, 0.65e-3) == 1  # dx 0.5 mm: (1 + 1) h^2 = 0.845 mm^2
    assert smoothing_passes(L_C_M, 0.325e-3) == 7  # dx 0.25 mm: 8 h^2 = 0.845 mm^2
    assert smoothing_passes(1.3e-3, 0.65e-3) == 3


def test_a_uniform_strain_is_kept():
    pos, idx, w, vol, h = _lattice(0.5e-3)
    e = np.full(len(pos), E_SCALE)
    out = np.asarray(nonlocal_strain(e, np.zeros_like(e), idx, w, vol, h, L_C_M))
    np.testing.assert_allclose(out, E_SCALE, rtol=1e-12)
    one = np.asarray(kernel_average(e, idx, w, vol, float(kernels.w(0.0, h))))
    np.testing.assert_allclose(one, E_SCALE, rtol=1e-12)


def test_tip_strain_converges_in_dx_while_the_local_one_does_not():
    """dx 0.5 / 0.25 mm (1 / 7 passes): measured 1.4261e-3 / 1.4279e-3 (local 1.68e-3 / 2.38e-3).
    dx 1 mm is not in the pair: there h = 1.3 mm > l_c and no pass is made."""
    dxs = (0.5e-3, 0.25e-3)
    local, averaged = [], []
    for dx in dxs:
        pos, idx, w, vol, h = _lattice(dx)
        e = _tip_field(pos)
        local.append(e.max())
        averaged.append(float(np.max(nonlocal_strain(e, 0 * e, idx, w, vol, h, L_C_M))))
    assert local[1] / local[0] == pytest.approx(np.sqrt(2.0), rel=1e-6)
    assert abs(averaged[1] / averaged[0] - 1.0) < 0.02


def test_a_cracked_particle_does_not_spread_its_opening():
    """A failed particle (D = 1) whose matrix strain is 100 times the rest adds nothing to its
    intact neighbours' drive (it carries no stress); its own drive is the average it sees."""
    pos, idx, w, vol, h = _lattice(0.5e-3)
    e = np.full(len(pos), E_SCALE)
    d = np.zeros(len(pos))
    k = int(np.argmin(np.hypot(*(pos - SIZE_M / 2).T)))
    e[k], d[k] = 100 * E_SCALE, 1.0
    out = np.asarray(nonlocal_strain(e, d, idx, w, vol, h, L_C_M))
    others = np.delete(out, k)
    assert others.max() <= E_SCALE * (1 + 1e-12)
    assert others.min() > 0.5 * E_SCALE  # one missing neighbour of ~20 lowers it a little


SCENE = ["specimen.width_mm=10", "specimen.height_mm=20", "flaws.0.length_mm=4",
         "flaws.0.width_mm=1", "flaws.0.centre_mm=[5.0,10.0]", "loading.platen_speed_m_s=2.0",
         "loading.final_strain=0.003"]


def _run(dx_mm: float, *sets: str):
    from rocksph_jax import initial_state, run_chunked
    from tests._sph import setup

    s = setup(None, *SCENE, f"specimen.dx_mm={dx_mm}", *sets)
    st = initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    return run_chunked(s.model, s.params, st, s.n_steps, chunk_steps=s.n_steps,
                       progress=False).state


def test_no_pass_at_dx_1mm_takes_the_local_path():
    """At dx 1 mm (h = 1.3 mm > l_c) the step gets no drive strain: the local code path, the
    same compiled physics as l_c = 0."""
    from rocksph_jax.sph import integrate
    from tests._sph import setup

    s = setup(None, *SCENE, "specimen.dx_mm=1", "model.damage_length_mm=0.9")
    assert s.model.damage_length_m > 0
    assert integrate._damage_strain(s.model, s.params, None, None) is None
