"""Cost-aware refinement of a planned polyline: shortcuts and vertex moves that lower the cost.

OMPL's own path simplifier ignores a custom objective and straightens risk-aware detours
away, so :func:`planners.planning.plan` refines its solutions here instead. Every accepted
change lowers the objective of :mod:`planners.objectives` (length, risk integral and a map
of dynamics' cost, the upstream one by each segment's heading) and keeps the path
collision-free; the kernels are numba over cell units.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from planners.integrals import BLOCKED, segment_cost
from planners.objectives import CostGrid

# Path refinement splits segments to at most this length (m) first, so that a shortcut
# may start or end inside a long segment and a bend can form anywhere.
REFINE_SPACING_M = 0.5
# Rounds of split, relax and shortcut; later rounds rarely gain a fraction of a percent.
REFINE_ROUNDS = 2
# Vertex relaxation tries moves of this length first and halves it down to the smallest
# (m): from a good fraction of an aisle's width down to half a 5 cm cell.
RELAX_FIRST_STEP_M = 0.4
RELAX_LAST_STEP_M = 0.025
# Sweeps over the vertices per step length, at most (each sweep that moves nothing ends
# that step length early).
RELAX_SWEEPS = 8
# A shortcut replaces a sub-path when it costs no more than this fraction above it (pure
# rounding; collinear vertices are dropped).
SHORTCUT_TOLERANCE = 1e-12
# A vertex move must lower the cost of its two segments by at least this fraction, so that
# rounding noise never moves a vertex.
RELAX_GAIN = 1e-9


def refine_path(cost_grid: CostGrid, path_grid: ArrayLike) -> NDArray[np.float64]:
    """Lower a grid-frame path's objective locally; deterministic, end points kept.

    A greedy cost-aware shortcut first, then :data:`REFINE_ROUNDS` rounds of: split the
    segments to at most :data:`REFINE_SPACING_M`; relax the vertices (move each one a step
    in one of eight directions when that lowers the cost of its two segments and keeps them
    collision-free, halving the step from :data:`RELAX_FIRST_STEP_M` to
    :data:`RELAX_LAST_STEP_M`); shortcut again. Every accepted change lowers the objective
    (up to rounding), so the result never costs more than the input and stays in its
    homotopy class up to shortcuts.

    Args:
        cost_grid: Blocked cells and cost per metre.
        path_grid: ``(K, 2)`` collision-free grid-frame polyline (m).

    Returns:
        ``(M, 2)`` collision-free grid-frame polyline (m).
    """
    res = cost_grid.resolution_m
    costs = (cost_grid.values, cost_grid.flow, cost_grid.directional, cost_grid.blocked)
    cells = np.asarray(path_grid, dtype=float).reshape(-1, 2) / res
    cells = cells[_greedy_shortcut(*costs, cells, SHORTCUT_TOLERANCE)]
    for _ in range(REFINE_ROUNDS):
        dense = _split(cells, REFINE_SPACING_M / res)
        first, last = RELAX_FIRST_STEP_M / res, RELAX_LAST_STEP_M / res
        relaxed = _relax(*costs, dense, first, last, RELAX_SWEEPS)
        cells = relaxed[_greedy_shortcut(*costs, relaxed, SHORTCUT_TOLERANCE)]
    return cells * res


def _split(path: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Insert evenly spaced points so no segment of ``(K, 2)`` is longer than ``spacing``."""
    delta = np.diff(path, axis=0)
    pieces = np.maximum(np.ceil(np.hypot(delta[:, 0], delta[:, 1]) / spacing), 1).astype(int)
    seg = np.repeat(np.arange(len(delta)), pieces)
    frac = (np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)) / np.repeat(
        pieces, pieces
    )
    points = path[seg] + frac[:, None] * delta[seg]
    return np.vstack([points, path[-1:]])


@numba.njit(cache=True)
def _greedy_shortcut(values, flow, directional, blocked, points, tolerance):
    """Indices of the vertices kept by one greedy shortcut pass over ``(K, 2)`` cell points."""
    k = points.shape[0]
    prefix = np.zeros(k)
    for i in range(k - 1):
        (x0, y0), (x1, y1) = points[i], points[i + 1]
        seg = segment_cost(values, flow, directional, blocked, x0, y0, x1, y1, False)
        prefix[i + 1] = prefix[i] + seg
    keep = [0]
    i = 0
    while i < k - 1:
        j = k - 1
        while j > i + 1:
            (x0, y0), (x1, y1) = points[i], points[j]
            c = segment_cost(values, flow, directional, blocked, x0, y0, x1, y1, True)
            if c != BLOCKED and c <= (prefix[j] - prefix[i]) * (1.0 + tolerance):
                break
            j -= 1
        keep.append(j)
        i = j
    return np.array(keep)


@numba.njit(cache=True)
def _relax(values, flow, directional, blocked, points, first_step, last_step, sweeps):
    """Vertex relaxation of a ``(K, 2)`` cell-unit polyline (a new array; ends fixed).

    Gauss-Seidel sweeps: each inner vertex moves to the best of eight neighbours at the
    current step length when that lowers the cost of its two adjacent segments and both
    stay free; the step halves from ``first_step`` while it is at least ``last_step``.
    """
    p = points.copy()
    k = p.shape[0]
    h, w = values.shape
    diag = math.sqrt(0.5)
    dirs = np.array(
        [
            [1.0, 0.0],
            [-1.0, 0.0],
            [0.0, 1.0],
            [0.0, -1.0],
            [diag, diag],
            [diag, -diag],
            [-diag, diag],
            [-diag, -diag],
        ]
    )
    step = first_step
    while step >= last_step:
        for _ in range(sweeps):
            moved = False
            for i in range(1, k - 1):
                ax, ay, bx, by = p[i - 1, 0], p[i - 1, 1], p[i + 1, 0], p[i + 1, 1]
                best_x, best_y = p[i, 0], p[i, 1]
                best = segment_cost(
                    values, flow, directional, blocked, ax, ay, best_x, best_y, False
                )
                best += segment_cost(
                    values, flow, directional, blocked, best_x, best_y, bx, by, False
                )
                for d in range(8):
                    qx = p[i, 0] + step * dirs[d, 0]
                    qy = p[i, 1] + step * dirs[d, 1]
                    if qx < 0.0 or qy < 0.0 or qx >= w or qy >= h:
                        continue
                    c1 = segment_cost(values, flow, directional, blocked, ax, ay, qx, qy, True)
                    if c1 == BLOCKED or c1 >= best:
                        continue
                    c2 = segment_cost(values, flow, directional, blocked, qx, qy, bx, by, True)
                    if c2 != BLOCKED and c1 + c2 < best * (1.0 - RELAX_GAIN):
                        best, best_x, best_y = c1 + c2, qx, qy
                if best_x != p[i, 0] or best_y != p[i, 1]:
                    p[i, 0], p[i, 1] = best_x, best_y
                    moved = True
            if not moved:
                break
        step *= 0.5
    return p
