"""Neighbour search equals brute force; overflow is sticky, reported and recovered."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rocksph_jax.sph import integrate, neighbours
from tests import _scales, _sph


def _as_sets(nl):
    idx, mask = np.asarray(nl.idx), np.asarray(nl.mask)
    return [set(idx[i][mask[i]].tolist()) for i in range(idx.shape[0])]


def _grid(cutoff, capacity=16, w=0.02, h=0.03):
    return neighbours.CellGrid.around_box(w, h, cutoff, capacity, margin_m=2 * cutoff)


@pytest.mark.parametrize("seed", [0, 1])
def test_random_cloud_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    X0 = rng.uniform([0, 0], [0.02, 0.03], size=(600, 2))
    cutoff = 2.9e-3
    nl = neighbours.build(
        jnp.asarray(X0), jnp.zeros_like(jnp.asarray(X0)), cutoff, 48, _grid(cutoff, 24)
    )
    assert not bool(nl.overflow)
    assert _as_sets(nl) == neighbours.brute_force(X0, cutoff)


def test_deformed_lattice_equals_brute_force():
    dx = 1e-3
    i, j = np.meshgrid(np.arange(20), np.arange(30), indexing="ij")
    X0 = np.stack([(i.ravel() + 0.5) * dx, (j.ravel() + 0.5) * dx], -1)
    rng = np.random.default_rng(3)
    # shear plus compression plus noise, some particles pushed out of the box
    u = np.stack([0.2 * X0[:, 1], -0.1 * X0[:, 1]], -1) + rng.normal(0, 0.2 * dx, X0.shape)
    u[:5] += [0.03, 0.0]
    cutoff = 2.9 * dx
    nl = neighbours.build(jnp.asarray(X0), jnp.asarray(u), cutoff, 48, _grid(cutoff, 24))
    assert not bool(nl.overflow)
    assert _as_sets(nl) == neighbours.brute_force(X0 + u, cutoff)
    # pairs are symmetric (needed for momentum conservation)
    sets = _as_sets(nl)
    assert all(i in sets[j] for i in range(len(sets)) for j in sets[i])


def test_compiled_build_is_the_op_by_op_build():
    """The host-side builds (initial table, rebuild after a growth) go through one compiled
    program; it must give the table the op-by-op build gives, bitwise, on a deformed lattice."""
    s = _sph.setup(None, "specimen.dx_mm=2")
    X0 = jnp.asarray(s.particles.X0, jnp.float32)
    u = jnp.asarray(np.random.default_rng(5).normal(0, 0.05 * s.model.dx_m, X0.shape),
                    jnp.float32)
    eager = integrate.rebuild_neighbours(s.model, X0, u)
    compiled = integrate.rebuild_neighbours_compiled(s.model, X0, u)
    for a, b in zip(jax.tree_util.tree_leaves(eager), jax.tree_util.tree_leaves(compiled),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert not bool(compiled.overflow)
    assert _as_sets(compiled) == neighbours.brute_force(np.asarray(X0 + u), s.model.cutoff_m)


def test_overflow_is_detected_and_sticky():
    rng = np.random.default_rng(0)
    X0 = jnp.asarray(rng.uniform([0, 0], [0.01, 0.01], size=(300, 2)))
    cutoff = 3e-3
    small = neighbours.build(X0, jnp.zeros_like(X0), cutoff, 8, _grid(cutoff, 64, 0.01, 0.01))
    assert bool(small.overflow)
    need = int(small.max_count)
    assert need > 8
    again = neighbours.build(
        X0, jnp.zeros_like(X0), cutoff, 8, _grid(cutoff, 64, 0.01, 0.01), previous=small
    )
    assert bool(again.overflow)  # sticky
    big = neighbours.build(X0, jnp.zeros_like(X0), cutoff, need, _grid(cutoff, 64, 0.01, 0.01))
    assert not bool(big.overflow)
    assert _as_sets(big) == neighbours.brute_force(np.asarray(X0), cutoff)
    # a too-small cell capacity is an overflow too, never a silent drop
    crowded = neighbours.build(X0, jnp.zeros_like(X0), cutoff, need, _grid(cutoff, 2, 0.01, 0.01))
    assert bool(crowded.overflow) and int(crowded.max_cell_count) > 2


def test_needs_rebuild_at_half_skin():
    X0 = jnp.zeros((4, 2))
    nl = neighbours.build(
        X0 + jnp.arange(4.0)[:, None] * 1e-3, jnp.zeros((4, 2)), 3e-3, 4, _grid(3e-3, 8)
    )
    u = jnp.zeros((4, 2)).at[2, 0].set(0.24e-3)
    assert not bool(neighbours.needs_rebuild(nl, u, 0.5e-3))
    assert bool(neighbours.needs_rebuild(nl, u.at[2, 0].set(0.26e-3), 0.5e-3))


def _squeezed_lattice(c=0.105, n=15, dx=1e-3):
    """A lattice squeezed vertically by c: within 2.7 dx each inner particle then has the 20
    lattice neighbours of 2.6 dx plus 6 at ~2.685 dx ((+-2, +-2) and (0, +-3)), in the skin."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    X0 = np.stack([(i.ravel() + 0.5) * dx, (j.ravel() + 0.5) * dx], -1)
    u = np.stack([np.zeros(n * n), -c * X0[:, 1]], -1)
    return jnp.asarray(X0), jnp.asarray(u)


def test_a_crowded_row_thins_the_shell_before_it_overflows():
    """Support 2.6 dx, list radius 2.7 dx, K 20 < 26 candidates: the table keeps the shell of
    half the skin (every row fits there), holds exactly the pairs within it (so every pair
    within the support), records the thinner skin, and is rebuilt at half of it; K 16 (fewer
    than the support holds) overflows with the full-radius count; K 28 keeps the full skin."""
    dx, support, cutoff = 1e-3, 2.6e-3, 2.7e-3
    X0, u = _squeezed_lattice()
    pos = np.asarray(X0 + u)
    grid = _grid(cutoff, 32, 0.016, 0.016)
    thin = neighbours.build(X0, u, cutoff, 20, grid, support_m=support)
    assert not bool(thin.overflow) and int(thin.max_count) == 20
    assert float(thin.skin_fraction) == 0.5
    assert _as_sets(thin) == neighbours.brute_force(pos, support + 0.05 * dx)
    assert all(a >= b for a, b in zip(_as_sets(thin), neighbours.brute_force(pos, support),
                                      strict=True))
    step = jnp.zeros_like(u).at[7, 0].set(0.03 * dx)  # past half the thin skin, not the full
    assert bool(neighbours.needs_rebuild(thin, u + step, cutoff - support))
    full = neighbours.build(X0, u, cutoff, 28, grid, support_m=support)
    assert float(full.skin_fraction) == 1.0 and int(full.max_count) == 26
    assert _as_sets(full) == neighbours.brute_force(pos, cutoff)
    assert not bool(neighbours.needs_rebuild(full, u + step, cutoff - support))
    over = neighbours.build(X0, u, cutoff, 16, grid, support_m=support)
    assert bool(over.overflow) and int(over.max_count) == 26  # what a full-skin table needs


def test_a_thinned_table_is_a_speed_setting_only():
    """K 20, the lattice count within the list radius 2.7 dx, on a specimen squeezed
    sideways by 10.5 % (stress free; 26 candidates per inner row, as in the lattice above):
    its rows are thinned to half the skin and rebuilt sooner; K 28 never thins. The two runs
    agree to round-off: the shell decides when the table is rebuilt, not what is summed.
    Default physics on the flawed 20 x 40 mm specimen at dx 2 mm, float64, fast platen."""
    s = _sph.setup(None, "specimen.width_mm=20", "specimen.height_mm=40", "specimen.dx_mm=2",
                   "flaws.0.length_mm=6", "flaws.0.centre_mm=[10.0,20.0]",
                   "loading.platen_speed_m_s=2.0", 'numerics.dtype="float64"')
    sim = jax.jit(integrate.simulate, static_argnums=(0, 3))
    runs = {}
    for k in (20, 28):
        model = s.model.replace(neighbour_capacity=k)
        st = integrate.initial_state(model, s.params, s.particles.X0, s.particles.edge_weight)
        x = st.X0[:, 0] - 0.5 * model.width_m
        st = st.replace(u=st.u.at[:, 0].set(-0.105 * x))
        st = st.replace(nbrs=integrate.rebuild_neighbours(model, st.X0, st.u))
        if k == 20:
            assert float(st.nbrs.skin_fraction) == 0.5
        runs[k] = sim(model, s.params, st, 800)
    (thin, _), (wide, _) = runs[20], runs[28]
    assert not bool(thin.nbrs.overflow) and not bool(wide.nbrs.overflow)
    assert int(thin.nbrs.n_builds) > int(wide.nbrs.n_builds) >= 2
    _scales.assert_runs_close(runs[20], runs[28], s, rtol=1e-10)


def test_the_skin_is_a_speed_setting_only():
    """A thinner skin and the smaller table it allows (`numerics.skin_over_dx` 0.1, K 24, the
    defaults) give the run of the earlier skin (0.3, K 32) to round-off: the list radius only
    decides how often the table is rebuilt, never which pairs within 2h are summed. Default
    physics on a flawed 20 x 40 mm specimen at dx 2 mm, float64, a fast platen so that both
    skins rebuild."""
    s = _sph.setup(None, "specimen.width_mm=20", "specimen.height_mm=40", "specimen.dx_mm=2",
                   "flaws.0.length_mm=6", "flaws.0.centre_mm=[10.0,20.0]",
                   "loading.platen_speed_m_s=2.0", 'numerics.dtype="float64"')
    assert (s.model.skin_over_dx, s.model.neighbour_capacity) == (0.1, 24)
    sim = jax.jit(integrate.simulate, static_argnums=(0, 3))
    runs = {}
    for skin, k in ((0.1, 24), (0.3, 32)):
        model = s.model.replace(skin_over_dx=skin, neighbour_capacity=k)
        st = integrate.initial_state(model, s.params, s.particles.X0, s.particles.edge_weight)
        runs[skin] = sim(model, s.params, st, 800)
    (thin, _), (thick, _) = runs[0.1], runs[0.3]
    assert not bool(thin.nbrs.overflow) and not bool(thick.nbrs.overflow)
    assert int(thin.nbrs.n_builds) > int(thick.nbrs.n_builds) >= 2
    _scales.assert_runs_close(runs[0.1], runs[0.3], s, rtol=1e-10)


def test_a_restart_written_before_the_table_recorded_its_skin_still_loads():
    """Run files from before `NeighbourList.skin_fraction` lack `nbrs_skin_fraction`: the
    template's table (built at the full skin) supplies it; any other missing leaf is still
    refused."""
    from rocksph_jax.run import records

    s = _sph.setup(None, "specimen.dx_mm=2")
    st = integrate.initial_state(s.model, s.params, s.particles.X0, s.particles.edge_weight)
    arrays = records.restart_arrays(st)
    old = {k: v for k, v in arrays.items() if k != "nbrs_skin_fraction"}
    back = records.state_from_arrays(st, old)
    assert float(back.nbrs.skin_fraction) == float(st.nbrs.skin_fraction) == 1.0
    np.testing.assert_array_equal(np.asarray(back.nbrs.idx), arrays["nbrs_idx"])
    with pytest.raises(ValueError, match="restart data lacks 'nbrs_u_ref'"):
        records.state_from_arrays(st, {k: v for k, v in old.items() if k != "nbrs_u_ref"})
