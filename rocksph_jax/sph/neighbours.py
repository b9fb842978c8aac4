"""Fixed-radius neighbour search: cell list by sort, dense (N, K) table + mask, sticky overflow.

The build runs inside jit. Particles are binned into square cells of side >= cutoff on a fixed
grid (`CellGrid`, static); a stable sort by cell id gives each cell a contiguous run of particles
(`cell_capacity` slots are read per cell). For every particle the 3 x 3 block of cells around it
is scanned, candidates within `cutoff` are kept, and the first K of them fill row i of the table.

Never a silently dropped neighbour: if a cell holds more than `cell_capacity` particles or a
particle has more than K neighbours, `overflow` is set (sticky: it stays set until the host
rebuilds with larger capacities) and `max_count` / `max_cell_count` tell the host what is needed.
Padded slots hold the particle's own index with `mask = False`.

A thinner shell where a few rows crowd (`support_m`): the list radius is the kernel support
plus a skin, and the skin only decides how long the table stays valid (a rebuild once some
particle has moved half of it), never which pairs within the support are summed. When some
row has more than K candidates within the full radius, the build tries the shell at half and
a quarter of the skin and keeps the widest one within which every row fits K; the table
records that fraction (`skin_fraction`), so it is rebuilt sooner instead of every row
growing for the few crushed particles past a peak. Only when the row does not fit at a
quarter skin is it an overflow.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

__all__ = ["CellGrid", "NeighbourList", "build", "needs_rebuild", "brute_force"]


@dataclasses.dataclass(frozen=True)
class CellGrid:
    """Static binning grid: origin (m), cell side (m), counts. Particles outside are clamped into
    the border cells (still found; crowding there shows up as a cell overflow)."""

    origin_x: float
    origin_y: float
    cell_m: float
    nx: int
    ny: int
    cell_capacity: int

    @staticmethod
    def around_box(
        width_m: float, height_m: float, cutoff_m: float, cell_capacity: int, margin_m: float = 0.0
    ) -> CellGrid:
        """Grid covering [-margin, width + margin] x [-margin, height + margin] plus one cell."""
        cell = cutoff_m
        nx = int(math.ceil((width_m + 2 * margin_m) / cell)) + 2
        ny = int(math.ceil((height_m + 2 * margin_m) / cell)) + 2
        return CellGrid(-margin_m - cell, -margin_m - cell, cell, nx, ny, cell_capacity)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class NeighbourList:
    """Dense neighbour table. idx, mask: (N, K); u_ref: (N, 2) displacement at the last build (m).

    overflow: () bool, sticky. max_count: () int32, the largest neighbour count found by any
    build (within the shell it kept; within the full radius where none fitted). max_cell_count:
    () int32, the fullest cell seen. n_builds: () int32. skin_fraction: () float, the part of
    the skin beyond the support that this table holds every pair of (1, 0.5 or 0.25).
    """

    idx: jax.Array
    mask: jax.Array
    u_ref: jax.Array
    overflow: jax.Array
    max_count: jax.Array
    max_cell_count: jax.Array
    n_builds: jax.Array
    skin_fraction: jax.Array

    @property
    def capacity(self) -> int:
        return self.idx.shape[1]


def _cell_coords(pos: jax.Array, grid: CellGrid) -> tuple[jax.Array, jax.Array]:
    cx = jnp.floor((pos[:, 0] - grid.origin_x) / grid.cell_m).astype(jnp.int32)
    cy = jnp.floor((pos[:, 1] - grid.origin_y) / grid.cell_m).astype(jnp.int32)
    return jnp.clip(cx, 0, grid.nx - 1), jnp.clip(cy, 0, grid.ny - 1)


def _pair_d2(X0: jax.Array, u: jax.Array, i: jax.Array, j: jax.Array) -> jax.Array:
    """Squared distance with pair vectors formed as X0_ij + u_ij (keeps float32 digits)."""
    d = (X0[i] - X0[j]) + (u[i] - u[j])
    return jnp.sum(d * d, axis=-1)


@jax.named_call
def build(
    X0: jax.Array,
    u: jax.Array,
    cutoff_m: float,
    capacity: int,
    grid: CellGrid,
    previous: NeighbourList | None = None,
    support_m: float | None = None,
) -> NeighbourList:
    """Build the (N, capacity) table for positions X0 + u (both (N, 2), m). `support_m`
    (m, < cutoff): the kernel support, which enables the thinner shell of the module
    docstring; None keeps every pair within `cutoff_m` or overflows."""
    n = X0.shape[0]
    C = grid.cell_capacity
    pos = X0 + u
    cx, cy = _cell_coords(pos, grid)
    cell_id = cx * grid.ny + cy
    order = jnp.argsort(cell_id, stable=True).astype(jnp.int32)
    sorted_ids = cell_id[order]
    all_cells = jnp.arange(grid.nx * grid.ny, dtype=jnp.int32)
    start = jnp.searchsorted(sorted_ids, all_cells, side="left").astype(jnp.int32)
    count = jnp.searchsorted(sorted_ids, all_cells, side="right").astype(jnp.int32) - start

    offs = jnp.array([(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)], dtype=jnp.int32)
    ncx = cx[:, None] + offs[None, :, 0]  # (N, 9)
    ncy = cy[:, None] + offs[None, :, 1]
    inside = (ncx >= 0) & (ncx < grid.nx) & (ncy >= 0) & (ncy < grid.ny)
    ncell = jnp.where(inside, ncx * grid.ny + ncy, 0)
    slot = jnp.arange(C, dtype=jnp.int32)
    pos_in_sorted = start[ncell][:, :, None] + slot[None, None, :]  # (N, 9, C)
    valid = inside[:, :, None] & (slot[None, None, :] < count[ncell][:, :, None])
    cand = order[jnp.clip(pos_in_sorted, 0, n - 1)].reshape(n, 9 * C)
    valid = valid.reshape(n, 9 * C)
    rows = jnp.arange(n, dtype=jnp.int32)
    d2 = _pair_d2(X0, u, rows[:, None], cand)
    valid = valid & (cand != rows[:, None])
    valid, n_found, fraction = _widest_fitting_shell(valid, d2, cutoff_m, support_m, capacity)
    # compaction: the j-th valid candidate of a row goes to slot j (slot K is a discard bin);
    # a cumsum + scatter is ~8x faster on CPU than top_k / argsort over the candidate rows
    slot_of = jnp.cumsum(valid, axis=1, dtype=jnp.int32) - 1
    slot_of = jnp.where(valid & (slot_of < capacity), slot_of, capacity)
    table = jnp.broadcast_to(rows[:, None], (n, capacity + 1))
    idx = table.at[rows[:, None], slot_of].set(cand)[:, :capacity]
    mask = jnp.arange(capacity, dtype=jnp.int32)[None, :] < jnp.minimum(n_found, capacity)[:, None]
    idx = jnp.where(mask, idx, rows[:, None])

    max_count = jnp.max(n_found).astype(jnp.int32)
    max_cell = jnp.max(count).astype(jnp.int32)
    overflow = (max_count > capacity) | (max_cell > C)
    if previous is not None:
        overflow = overflow | previous.overflow
        max_count = jnp.maximum(max_count, previous.max_count)
        max_cell = jnp.maximum(max_cell, previous.max_cell_count)
        n_builds = previous.n_builds + 1
    else:
        n_builds = jnp.array(1, jnp.int32)
    return NeighbourList(idx, mask, u, overflow, max_count, max_cell, n_builds, fraction)


# the fractions of the skin a build tries, widest first; powers of 2, so that the rebuild
# threshold (half the skin, squared) scales exactly and the full skin's is the caller's own
SHELLS = (1.0, 0.5, 0.25)


def _widest_fitting_shell(valid, d2, cutoff_m: float, support_m: float | None, capacity: int):
    """(valid within the kept radius (N, M), count per row (N,), fraction of the skin kept
    ()): the widest shell of `SHELLS` within which every row fits `capacity`, else the full
    radius. The full radius is `cutoff_m` itself: a build that fits there is the plain one."""
    one = jnp.ones((), d2.dtype)
    if support_m is None:
        valid = valid & (d2 < cutoff_m * cutoff_m)
        return valid, jnp.sum(valid, axis=1), one
    if not 0.0 < support_m < cutoff_m:
        raise ValueError(f"support_m = {support_m} is out of range: allowed (0, cutoff_m)")
    skin = cutoff_m - support_m
    radius2 = [cutoff_m * cutoff_m] + [(support_m + f * skin) ** 2 for f in SHELLS[1:]]
    inside = valid[None] & (d2[None] < jnp.asarray(radius2, d2.dtype)[:, None, None])  # (S,N,M)
    counts = jnp.sum(inside, axis=2)  # (S, N)
    fits = jnp.max(counts, axis=1) <= capacity
    k = jnp.where(jnp.any(fits), jnp.argmax(fits), 0)
    return inside[k], counts[k], jnp.asarray(SHELLS, d2.dtype)[k]


def needs_rebuild(nbrs: NeighbourList, u: jax.Array, skin_m: float) -> jax.Array:
    """True when some particle moved more than half the skin since the last build: half of
    `skin_m` times the fraction of it the table was built with (`skin_fraction`)."""
    d = u - nbrs.u_ref
    return jnp.max(jnp.sum(d * d, axis=1)) > (0.5 * skin_m) ** 2 * nbrs.skin_fraction ** 2


def brute_force(positions, cutoff_m: float) -> list[set[int]]:
    """Reference O(N^2) search on the host (numpy), for tests."""
    import numpy as np

    p = np.asarray(positions, dtype=np.float64)
    d2 = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)
    np.fill_diagonal(d2, np.inf)
    return [set(np.nonzero(row < cutoff_m**2)[0].tolist()) for row in d2]
