"""The exact grid reference: A* over cell centres on the same cost and validity as OMPL.

Moves join cell centres, 8-connected (the king's moves) or 16-connected (plus the knight's
moves, which cut the worst-case length excess of 8-connected paths over straight lines
from about 8 % to about 3 %). A move's cost is the exact line integral of
``1 + weight * risk`` (plus a map of dynamics' intensity cost, or the exact upstream cost
of the move's heading) and it is valid when it touches no blocked cell: the same
:func:`~planners.integrals.segment_cost` that OMPL's objective and motion validator use.
The heuristic ``min cell value x straight distance`` is admissible and consistent, so the
search returns the optimum over the lattice. The path is ``start -> its cell centre ->
... -> the goal's cell centre -> goal`` and is evaluated exactly like an OMPL plan, so
``OMPL objective / grid objective`` compares like with like (it can be slightly below 1:
OMPL's paths are not tied to the lattice).
"""

from __future__ import annotations

import heapq
import time

import numba
import numpy as np
from numpy.typing import ArrayLike

from planners.integrals import BLOCKED, segment_cost
from planners.objectives import CostGrid
from planners.planning import DEFAULT_WEIGHT, ROBOT_RADIUS_M, PlanResult, result_from_path
from worlds.errors import InputError
from worlds.grid import OccupancyGrid

KING_MOVES = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))
KNIGHT_MOVES = ((2, 1), (2, -1), (-2, 1), (-2, -1), (1, 2), (1, -2), (-1, 2), (-1, -2))
MOVES = {8: np.array(KING_MOVES), 16: np.array(KING_MOVES + KNIGHT_MOVES)}


def grid_plan(
    grid: OccupancyGrid,
    start: ArrayLike,
    goal: ArrayLike,
    cost: ArrayLike | None = None,
    *,
    weight: float = DEFAULT_WEIGHT,
    robot_radius_m: float = ROBOT_RADIUS_M,
    connectivity: int = 16,
    allow_unknown: bool = False,
    dynamics: ArrayLike | None = None,
    dynamics_weight: float = 0.0,
    dynamics_cost: str = "intensity",
) -> PlanResult:
    """The optimal lattice path for the objective :func:`planners.planning.plan` uses.

    Args:
        grid, start, goal, cost, weight, robot_radius_m: As for :func:`~planners.plan`.
        allow_unknown, dynamics, dynamics_weight, dynamics_cost: Likewise.
        connectivity: 8 or 16 moves per cell.

    Returns:
        A :class:`PlanResult` with planner ``grid_astar_<connectivity>``; ``iterations``
        counts the cells expanded.

    Raises:
        InputError: As :func:`~planners.plan`, and for an unsupported connectivity.
    """
    if connectivity not in MOVES:
        raise InputError(
            f"connectivity must be 8 or 16, got {connectivity!r}", field="connectivity"
        )
    cost_grid = CostGrid.build(
        grid, cost, weight, robot_radius_m, allow_unknown, dynamics, dynamics_weight, dynamics_cost
    )
    endpoints = cost_grid.check_endpoints(start, goal)
    t0 = time.perf_counter()
    (sx, sy), (gx, gy) = cost_grid.cell_of(endpoints)
    cells, expanded = _astar(
        cost_grid.values,
        cost_grid.flow,
        cost_grid.directional,
        cost_grid.blocked,
        MOVES[connectivity],
        sx,
        sy,
        gx,
        gy,
        cost_grid.min_value,
    )
    centres = (cells + 0.5) * cost_grid.resolution_m
    path = np.vstack([endpoints[:1], centres, endpoints[1:]])
    elapsed = time.perf_counter() - t0
    name = f"grid_astar_{connectivity}"
    return result_from_path(cost_grid, path, "exact", elapsed, name, int(expanded), 0)


@numba.njit(cache=True)
def _astar(values, flow, directional, blocked, moves, sx, sy, gx, gy, min_value):
    """A* from cell ``(sx, sy)`` to ``(gx, gy)``; ``(K, 2)`` cells ``(ix, iy)`` and expansions.

    Edge costs are :func:`segment_cost` between cell centres (cell units); the goal must be
    reachable (checked by the caller).
    """
    h, w = values.shape
    n = h * w
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    start = sy * w + sx
    target = gy * w + gx
    g[start] = 0.0
    heap = [(min_value * np.hypot(gx - sx, gy - sy), start)]
    expanded = 0
    while heap:
        _, node = heapq.heappop(heap)
        if closed[node]:
            continue
        closed[node] = True
        expanded += 1
        if node == target:
            break
        iy, ix = divmod(node, w)
        for m in range(moves.shape[0]):
            jx = ix + moves[m, 0]
            jy = iy + moves[m, 1]
            if jx < 0 or jy < 0 or jx >= w or jy >= h:
                continue
            nb = jy * w + jx
            if closed[nb] or blocked[jy, jx]:
                continue
            x0, y0, x1, y1 = ix + 0.5, iy + 0.5, jx + 0.5, jy + 0.5
            step = segment_cost(values, flow, directional, blocked, x0, y0, x1, y1, True)
            if step == BLOCKED:
                continue
            cand = g[node] + step
            if cand < g[nb]:
                g[nb] = cand
                parent[nb] = node
                heapq.heappush(heap, (cand + min_value * np.hypot(gx - jx, gy - jy), nb))
    count = 0
    node = target
    while node != -1:
        count += 1
        node = parent[node]
    out = np.empty((count, 2), np.int64)
    node = target
    for k in range(count - 1, -1, -1):
        out[k, 0] = node % w
        out[k, 1] = node // w
        node = parent[node]
    return out, expanded


def cost_ratio(result: PlanResult, reference: PlanResult) -> float:
    """``result.objective / reference.objective``: how close a plan gets to the grid optimum."""
    return result.objective / reference.objective
