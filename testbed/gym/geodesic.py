"""Distance to a goal along free space: the shaping of ``progress: geodesic``.

The env's progress reward is the fall of a distance to the goal from one step to the
next (potential-based shaping, Ng, Harada and Russell 1999: the sum over an episode
telescopes, so the best policy is unchanged). With the straight-line distance a goal
behind a shelf row is a local optimum: the robot is paid for driving at the shelf.
:func:`geodesic_field` gives the length of the shortest 8-connected path over the cells
the robot's centre may occupy (:meth:`~worlds.grid.OccupancyGrid.traversable` at the
robot's radius) from every cell to the goal's, by Dijkstra's algorithm (compiled; one
field per episode). :class:`GeodesicDistance` measures it on cells of at least
:data:`CELL_M` (blocks of the env's grid cells, a block free when all its cells are),
so the shipped warehouse's field takes some 30 ms; cells that cannot reach the goal are
``inf``.
"""

from __future__ import annotations

import heapq
import math

import numba
import numpy as np
from numpy.typing import NDArray

from worlds.grid import OccupancyGrid
from worlds.se2 import inverse

_DIAGONAL = math.sqrt(2.0)
# The least cell side of the distance field (m).
CELL_M = 0.1


@numba.njit(cache=True)
def _dijkstra(
    free: NDArray[np.bool_], gy: int, gx: int, step_m: float
) -> NDArray[np.float64]:  # pragma: no cover - compiled
    h, w = free.shape
    dist = np.full((h, w), np.inf)
    dist[gy, gx] = 0.0
    heap = [(0.0, gy, gx)]
    while heap:
        d, y, x = heapq.heappop(heap)
        if d > dist[y, x]:
            continue
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                if dy == 0 and dx == 0:
                    continue
                ny, nx = y + dy, x + dx
                if ny < 0 or ny >= h or nx < 0 or nx >= w or not free[ny, nx]:
                    continue
                nd = d + step_m * (_DIAGONAL if dy != 0 and dx != 0 else 1.0)
                if nd < dist[ny, nx]:
                    dist[ny, nx] = nd
                    heapq.heappush(heap, (nd, ny, nx))
    return dist


def geodesic_field(
    free: NDArray[np.bool_], goal_cell: tuple[int, int], resolution_m: float
) -> NDArray[np.float64]:
    """``(H, W)`` metres from every cell to ``goal_cell`` along ``free`` cells.

    Args:
        free: ``(H, W)`` cells a path may cross.
        goal_cell: ``(ix, iy)`` the goal's cell; it counts as free.
        resolution_m: Cell size (m).

    Returns:
        Path lengths over 8-connected moves (1 or sqrt(2) cells), ``inf`` where the goal
        cannot be reached.
    """
    ix, iy = goal_cell
    mask = np.array(free, dtype=np.bool_)
    mask[iy, ix] = True
    return _dijkstra(mask, int(iy), int(ix), float(resolution_m))


class GeodesicDistance:
    """The distance along free space to an episode's goal, looked up one point at a time.

    Args:
        grid: The env's occupancy grid.
        radius_m: The robot's radius: paths keep its centre this far from obstacles.
    """

    def __init__(self, grid: OccupancyGrid, radius_m: float) -> None:
        self._grid = grid
        k = max(1, round(CELL_M / grid.resolution_m))
        free = grid.traversable(radius_m)
        h, w = -(-free.shape[0] // k) * k, -(-free.shape[1] // k) * k
        padded = np.zeros((h, w), bool)
        padded[: free.shape[0], : free.shape[1]] = free
        self._free = padded.reshape(h // k, k, w // k, k).all(axis=(1, 3))
        self._cell_m = grid.resolution_m * k
        self._field = np.full(self._free.shape, np.inf)
        # The world-to-grid transform as floats, as CostLayer.at applies it.
        tx, ty, yaw = inverse(grid.origin).tolist()
        self._to_grid = (tx, ty, float(np.cos(yaw)), float(np.sin(yaw)))

    def reset(self, goal_xy: NDArray[np.float64], start: NDArray[np.float64]) -> float:
        """Measure every cell's distance to ``goal_xy`` (world, m); the distance from
        ``start`` (a world pose or point), :meth:`at`'s with no fallback."""
        h, w = self._free.shape
        gx, gy = self._grid.to_grid_frame(np.asarray(goal_xy, float)[:2]).tolist()
        ix, iy = math.floor(gx / self._cell_m), math.floor(gy / self._cell_m)
        cell = (min(max(ix, 0), w - 1), min(max(iy, 0), h - 1))
        self._field = geodesic_field(self._free, cell, self._cell_m)
        x, y = np.asarray(start, float)[:2].tolist()
        return self.at(x, y, math.inf)

    def at(self, x: float, y: float, fallback: float) -> float:
        """Metres along free space from the block under ``(x, y)`` to the goal's;
        ``fallback`` outside the grid or where no path leads."""
        tx, ty, c, s = self._to_grid
        res = self._cell_m
        ix = math.floor((tx + c * x - s * y) / res)
        iy = math.floor((ty + s * x + c * y) / res)
        h, w = self._field.shape
        d = float(self._field[iy, ix]) if 0 <= ix < w and 0 <= iy < h else math.inf
        return d if math.isfinite(d) else fallback
