"""Uniform grids (cell lists) for the compiled neighbour and ray kernels.

The nearest-neighbour kernel (``comms``) and the ray kernel (``sensors``) look for a
robot's neighbours, or for the robots its rays may hit, among the robots binned into
nearby cells rather than among all N robots of its arena: O(N) per arena instead of
O(N^2). The cell of a coordinate is a monotone function of it, so the cells spanned by
a box's two corners hold every binned point inside the box, whatever the rounding: the
callers take the points of those cells as candidates (a superset of the exact set) and
test them exactly as before, so the grid changes no result.

Compiled with numba where it is installed (the callers are compiled kernels). numba's
cache does not see changes here when it checks a caller's cache: after editing this
module, clear the ``__pycache__`` ``*.nbi`` / ``*.nbc`` files.
"""

from __future__ import annotations

import math

from numba import njit

# Arenas of at most this many robots are searched pair by pair: binning costs more than it
# saves there (and small swarms keep exactly their old code path).
BRUTE_FORCE_MAX = 32

# Points farther apart than this (m) are not binned: squared distances overflow there, and the
# callers' pair-by-pair loops keep their exact overflow behaviour.
_MAX_SPAN = 1e150


def _compiled(function):
    """``function`` compiled with numba (cached, nogil)."""
    return njit(cache=True, nogil=True)(function)


@_compiled
def cell_of(v, v0, inv, nc):  # pragma: no cover - compiled
    """The cell (0 .. nc - 1) of coordinate ``v`` on an axis from ``v0`` with cells 1 / inv long.

    Monotone in ``v`` (the subtraction, the product by inv > 0 and the clamp all round
    monotonically), so a box's end cells bracket the cell of every point in it; +-inf clamp
    to the end cells. ``v`` must not be NaN.
    """
    f = (v - v0) * inv
    return int(min(max(f, 0.0), nc - 1.0))


@_compiled
def box_pad(x, y, half):  # pragma: no cover - compiled
    """A box half-width at least ``half`` plus the rounding of the callers' distance tests.

    A point that a caller's test puts within ``half`` of (x, y) (sqrt(dx^2 + dy^2) or
    dx^2 + dy^2 against half^2, in floats) is within this of it on each axis, and so are the
    rounded box corners x +- the result: the relative term covers the rounding of the
    differences, squares and corners; the absolute one squares that underflow (below 1e-150).
    """
    return half + 1e-9 * (half + abs(x) + abs(y)) + 1e-150


@_compiled
def bin_points(points, use, side, max_cells, items, start):  # pragma: no cover - compiled
    """Bin the rows of ``points`` (x, y in columns 0, 1) where ``use`` into square cells.

    The used rows must have finite x, y (at least one); side >= 0. The grid covers their
    bounding box with cells of side >= ``side``, widened until there are at most ``max_cells``
    (start must hold max_cells + 1); the rows of cell c = cy * nx + cx are
    ``items[start[c]:start[c + 1]]``, ascending, so a run of cells of one grid row is one
    slice of items. Returns (x0, y0, inv, nx, ny), the cell of x being
    ``cell_of(x, x0, inv, nx)``; nx = 0 (nothing binned) if the points span more than
    ``_MAX_SPAN``.
    """
    n = points.shape[0]
    x0 = y0 = math.inf
    x1 = y1 = -math.inf
    for j in range(n):
        if use[j]:
            x0 = min(x0, points[j, 0])
            x1 = max(x1, points[j, 0])
            y0 = min(y0, points[j, 1])
            y1 = max(y1, points[j, 1])
    sx = x1 - x0
    sy = y1 - y0
    if not (sx <= _MAX_SPAN and sy <= _MAX_SPAN):
        return 0.0, 0.0, 0.0, 0, 0
    side = max(side, sx / max_cells, sy / max_cells, math.sqrt(sx * sy / max_cells))
    if not side > 0.0:  # all the points at one place: one cell
        side = 1.0
    nx = int(sx / side) + 1
    ny = int(sy / side) + 1
    while nx * ny > max_cells:
        side *= 1.25
        nx = int(sx / side) + 1
        ny = int(sy / side) + 1
    inv = 1.0 / side
    n_cells = nx * ny
    # counting sort: counts, their prefix sums (the cells' starts), then each row at its cell's
    # cursor (which ends at the next cell's start, hence the shift back)
    for c in range(n_cells + 1):
        start[c] = 0
    for j in range(n):
        if use[j]:
            c = cell_of(points[j, 1], y0, inv, ny) * nx + cell_of(points[j, 0], x0, inv, nx)
            start[c + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    for j in range(n):
        if use[j]:
            c = cell_of(points[j, 1], y0, inv, ny) * nx + cell_of(points[j, 0], x0, inv, nx)
            items[start[c]] = j
            start[c] += 1
    for c in range(n_cells, 0, -1):
        start[c] = start[c - 1]
    start[0] = 0
    return x0, y0, inv, nx, ny
