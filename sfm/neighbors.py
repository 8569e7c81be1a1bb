"""Neighbour search: a uniform cell grid with agents counting-sorted by cell.

Agents are sorted so that each cell's agents are contiguous and cells are numbered row by row; the
candidates of an agent are then ``2 * reach + 1`` contiguous ranges (one per row of cells), which keeps the
force kernels streaming through memory. Each row range is only as wide as the cut-off circle allows at that
row's distance (``row_reach``), so with cells of a quarter of the cut-off (`MIN_CELL` at least) an agent scans
about 1.5 times the area of its cut-off circle instead of 2.9 times for a square of 3 x 3 cells of the cut-off's
size.
Neighbours are the agents at distance strictly below the cut-off. At constant density the work per agent
is constant, so a step is O(N). :meth:`CellGrid.all_pairs` is the same structure with one cell holding
everybody: the O(N²) reference path, sharing every line of force code with the fast path.

Independent worlds (``worlds``, one integer per agent) get a plane of cells each, numbered world after world:
a row range never leaves its world's plane, so no agent sees another world's agents, and the kernels are the
same ones (`row_range` finds the plane from the cell number).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from sfm._validate import extremes


# m: the default cells are at least this wide (or as wide as a shorter cut-off). A quarter of a short cut-off
# leaves a cell or two of agents per row range, and the ranges then cost more than the candidates they spare:
# with a 2 m cut-off (the scene rollout's people) cells of 2 m scanned 20-25 % faster than of 0.5 m, and with
# SPEC's 6 m cells of 2 m and of 1.5 m were within 1 %.
MIN_CELL = 2.0


@dataclass(frozen=True)
class CellGrid:
    """Agents sorted by cell.

    Attributes:
        origin: ``[2]`` lower-left corner of cell (0, 0), m.
        cell: cell side, m.
        nx, ny: number of cells along x and y.
        reach: rows of cells to visit above and below, ``ceil(cutoff / cell)``.
        row_reach: ``[2 reach + 1]`` cells to visit left and right in row offset ``dy`` (index ``dy + reach``).
        cell_start: ``[worlds * nx * ny + 1]`` offsets into the sorted order; cell (ix, iy) of world w is
            ``(w * ny + iy) * nx + ix``.
        order: ``[N]`` original index of each sorted agent.
        cell_of: ``[N]`` cell of each sorted agent.
    """

    origin: np.ndarray
    cell: float
    nx: int
    ny: int
    reach: int
    row_reach: np.ndarray
    cell_start: np.ndarray
    order: np.ndarray
    cell_of: np.ndarray

    @classmethod
    def build(cls, positions: np.ndarray, cutoff: float, *, cell: float | None = None,
              worlds: np.ndarray | None = None) -> "CellGrid":
        """Sort ``positions`` ``[N, 2]`` into cells of side ``cell`` (default ``cutoff / 4``, at least `MIN_CELL`
        or the cut-off itself if shorter).

        The cell grows when the agents are spread so widely that the grid would need more than about
        ``4 N`` cells, so memory stays O(N) whatever the positions. ``worlds`` ``[N]`` (int64, as
        `compact_worlds` returns them): one plane of cells per world number (None: one world).
        """
        n = len(positions)
        if n == 0:
            return cls.all_pairs(0)
        n_worlds = 1 if worlds is None else int(extremes(worlds)[1]) + 1
        worlds = np.zeros(n, np.int64) if worlds is None else worlds
        lo, hi = _bounds(positions)  # NumPy's min(axis=0) over [N, 2] is strided: 40x slower here
        extent = hi - lo
        side = max(cutoff / 4.0, min(cutoff, MIN_CELL)) if cell is None else float(cell)
        max_cells = 4 * n + 16
        side = max(side, math.sqrt(float(extent[0]) * float(extent[1]) * n_worlds / max_cells), 1e-6)
        nx = int(extent[0] // side) + 1
        ny = int(extent[1] // side) + 1
        while n_worlds * nx * ny > 4 * max_cells:  # one very long, thin extent
            side *= 2.0
            nx = int(extent[0] // side) + 1
            ny = int(extent[1] // side) + 1
        reach = int(math.ceil(cutoff / side))
        # Two agents whose cells are dy rows and dx columns apart are at least (|dy| - 1) and (|dx| - 1)
        # cells apart; visit a cell only when that lower bound is below the cut-off.
        row_reach = _row_reach(cutoff**2, side, reach)
        cell_start, order, cell_of = _counting_sort(positions, worlds, n_worlds, lo[0], lo[1], side, nx, ny)
        return cls(lo.astype(np.float64), side, nx, ny, reach, row_reach, cell_start, order, cell_of)

    def kernel_args(self) -> tuple:
        """``(order, cell_of, cell_start, nx, ny, reach, row_reach)``: the grid as `sfm._agents.agent_forces`
        takes it, after the sorted positions, velocities and kinds."""
        return self.order, self.cell_of, self.cell_start, self.nx, self.ny, self.reach, self.row_reach

    def max_candidates(self) -> int:
        """An upper bound on the agents any agent scans: window cells x the fullest cell, at most N."""
        return int(_max_candidates(self.cell_start, self.row_reach, self.nx, self.ny))

    @classmethod
    def all_pairs(cls, n: int, worlds: np.ndarray | None = None) -> "CellGrid":
        """One cell with every agent: the all-pairs reference path; with ``worlds`` (as in `build`), one cell
        per world holding its agents."""
        if worlds is not None and n:
            cell_start, order, cell_of = _counting_sort(np.zeros((n, 2)), worlds, int(extremes(worlds)[1]) + 1,
                                                        0.0, 0.0, 1.0, 1, 1)
            return cls(np.zeros(2), math.inf, 1, 1, 0, np.zeros(1, dtype=np.int64), cell_start, order, cell_of)
        return _one_cell(n)


@functools.lru_cache(maxsize=64)
def _one_cell(n: int) -> CellGrid:
    """`CellGrid.all_pairs` of one world of n agents, made once per n: a small step asks for it twice (the agent
    forces and the near field), and building it costs more than their scans. Shared: nothing writes to a grid."""
    return CellGrid(
        origin=np.zeros(2),
        cell=math.inf,
        nx=1,
        ny=1,
        reach=0,
        row_reach=np.zeros(1, dtype=np.int64),
        cell_start=np.array([0, n], dtype=np.int64),
        order=np.arange(n, dtype=np.int64),
        cell_of=np.zeros(n, dtype=np.int64),
    )


@njit(cache=True)
def _bounds(positions):
    """``(lo [2], hi [2])``: the smallest and the largest x and y of ``positions`` ``[N >= 1, 2]``."""
    lo = positions[0].copy()
    hi = positions[0].copy()
    for i in range(1, positions.shape[0]):
        for a in range(2):
            lo[a] = min(lo[a], positions[i, a])
            hi[a] = max(hi[a], positions[i, a])
    return lo, hi


def compact_worlds(worlds: np.ndarray | None) -> np.ndarray | None:
    """Checked worlds (int64 ``[N]``, non-negative; `sfm._validate.worlds`) as the grid takes them: unchanged
    when they are below N, else renumbered 0 .. K - 1 in order of their values, so that the grid never holds
    more planes than agents; None (one world) for None and when everybody is in world 0."""
    if worlds is None or not len(worlds):
        return worlds
    highest = int(extremes(worlds)[1])
    if highest == 0:
        return None  # everybody in world 0: one world (the same grids, without a plane per world)
    if highest < len(worlds):
        return worlds
    return np.unique(worlds, return_inverse=True)[1].astype(np.int64).reshape(-1)


@njit(cache=True)
def _row_reach(cutoff2, side, reach):
    """``[2 reach + 1]`` `CellGrid.row_reach`: the columns to visit in each row offset, for a cut-off whose
    square is ``cutoff2`` and cells of ``side``."""
    out = np.empty(2 * reach + 1, np.int64)
    for i in range(2 * reach + 1):
        gap = max(abs(i - reach) - 1, 0) * side
        out[i] = int(math.ceil(math.sqrt(max(cutoff2 - gap * gap, 0.0)) / side))
    return out


@njit(cache=True)
def _max_candidates(cell_start, row_reach, nx, ny):
    """`CellGrid.max_candidates`: window cells times the fullest cell, at most N (the fullest cell itself for
    a grid of one cell per world)."""
    n = cell_start[-1]
    fullest = 0
    for c in range(cell_start.shape[0] - 1):
        fullest = max(fullest, cell_start[c + 1] - cell_start[c])
    if nx * ny == 1:
        return fullest  # all pairs: the largest world
    window_cells = 0
    for r in row_reach:
        window_cells += 2 * min(r, nx) + 1
    return min(n, window_cells * fullest)


def largest_world(worlds: np.ndarray | None, n: int) -> int:
    """The agents of the most populous world among ``n`` (``worlds`` as `compact_worlds` returns them)."""
    return n if worlds is None or not n else int(_largest_count(worlds, int(extremes(worlds)[1]) + 1))


@njit(cache=True)
def _largest_count(worlds, n_worlds):
    counts = np.zeros(n_worlds, np.int64)
    for w in worlds:
        counts[w] += 1
    return counts.max()


@njit(cache=True)
def _counting_sort(positions, worlds, n_worlds, x0, y0, cell, nx, ny):
    # positions [N, 2], worlds [N] in 0 .. n_worlds - 1; returns cell_start [n_worlds*nx*ny + 1], order [N],
    # cell_of [N] (sorted)
    n = positions.shape[0]
    plane = nx * ny
    n_cells = n_worlds * plane
    cells = np.empty(n, np.int64)
    cell_start = np.zeros(n_cells + 1, np.int64)
    for i in range(n):
        ix = min(max(int((positions[i, 0] - x0) / cell), 0), nx - 1)
        iy = min(max(int((positions[i, 1] - y0) / cell), 0), ny - 1)
        c = worlds[i] * plane + iy * nx + ix
        cells[i] = c
        cell_start[c + 1] += 1
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    cursor = cell_start[:-1].copy()
    order = np.empty(n, np.int64)
    cell_of = np.empty(n, np.int64)
    for i in range(n):
        c = cells[i]
        order[cursor[c]] = i
        cell_of[cursor[c]] = c
        cursor[c] += 1
    return cell_start, order, cell_of


@njit(cache=True, inline="always")
def row_range(cell_start, c, nx, ny, reach, dy):
    """Sorted-index range ``[start, end)`` of the cells in row ``iy + dy`` within ``reach`` columns of cell ``c``,
    in the plane (world) of cell ``c``.

    Returns (0, 0) when that row is outside the grid.
    """
    plane = nx * ny
    base = (c // plane) * plane
    local = c - base
    ix = local % nx
    iy = local // nx + dy
    if iy < 0 or iy >= ny:
        return 0, 0
    lo = max(ix - reach, 0)
    hi = min(ix + reach, nx - 1)
    return cell_start[base + iy * nx + lo], cell_start[base + iy * nx + hi + 1]
