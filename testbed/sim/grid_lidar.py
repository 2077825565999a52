"""The simulator's grid lidar: exact ray casting on the rasterised world.

:class:`GridLidar` is what :class:`~testbed.sim.simulator.Simulator` casts its beams with
when ``lidar.backend`` is ``grid``: the world rasterised at ``lidar.grid_resolution_m``
(:meth:`~worlds.grid.OccupancyGrid.from_world`, a cell occupied when its centre lies in a
box) and :func:`worlds.raycast.raycast` on it, which is exact for that grid. Against the
PyBullet backend's exact box faces it differs by the rasterisation: up to half a cell
(more on beams grazing a face), see ``tests/sim/test_grid_lidar.py``.

Rasterised worlds are shared: every simulator of one process on the same obstacles,
bounds and resolution uses one grid (and so one distance field), built once.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np
from numpy.typing import NDArray

from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec
from worlds.raycast import raycast
from worlds.world import World

# Rasterised worlds kept per process (a warehouse at 5 cm is a few megabytes).
_GRID_CACHE_SIZE = 8
_GRIDS: OrderedDict[str, OccupancyGrid] = OrderedDict()


def world_grid(world: World, resolution_m: float) -> OccupancyGrid:
    """The world rasterised at ``resolution_m``, shared by every caller in the process.

    Keyed by what the rasterisation reads (bounds, boxes, resolution), so two equal
    worlds share a grid and an edited world gets its own.
    """
    key = hashlib.sha256(
        np.array([*world.bounds, resolution_m], dtype=float).tobytes()
        + np.ascontiguousarray(world.box_array()).tobytes()
    ).hexdigest()
    grid = _GRIDS.get(key)
    if grid is None:
        grid = OccupancyGrid.from_world(world, resolution_m)
        grid.ray_clearance  # noqa: B018 (build the distance field once, for every user)
        _GRIDS[key] = grid
        while len(_GRIDS) > _GRID_CACHE_SIZE:
            _GRIDS.popitem(last=False)
    else:
        _GRIDS.move_to_end(key)
    return grid


class GridLidar:
    """Noise-free ranges of a lidar on the rasterised world.

    Args:
        world: The world; rasterised at ``lidar.grid_resolution_m`` (shared, see
            :func:`world_grid`).
        lidar: The lidar: beams, maximum range.
    """

    def __init__(self, world: World, lidar: LidarSpec) -> None:
        self.lidar = lidar
        self.grid = world_grid(world, lidar.grid_resolution_m)

    def expected_ranges(self, poses: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(N, B)`` ranges (m) for ``(N, 3)`` world poses; ``inf`` for no hit."""
        return raycast(self.grid, poses, self.lidar)
