"""The simulator's grid lidars: exact ray casting, or a lookup table, on the rasterised world.

:class:`GridLidar` is what :class:`~testbed.sim.simulator.Simulator` casts its beams with
when ``lidar.backend`` is ``grid`` or ``table``: the world rasterised at
``lidar.grid_resolution_m`` (:meth:`~worlds.grid.OccupancyGrid.from_world`, a cell
occupied when its centre lies in a box), and on it :class:`worlds.raycast.RayCaster` (exact
for that grid) or the lookup table of :mod:`worlds.raycast_table` (directions quantised
to ``lidar.table_angle_bins``). Against the PyBullet backend's exact box faces the grid
differs by the rasterisation: up to half a cell (more on beams grazing a face), see
``tests/sim/test_grid_lidar.py``.

Assets are shared: every simulator of one process on the same obstacles, bounds and
resolution uses one grid (and so one distance field), built once; tables come from the
disk cache (:func:`worlds.raycast_table.load_or_build`) memory-mapped, so the processes
of a vector env share one copy.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import numpy as np
from numpy.typing import NDArray

from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec
from worlds.raycast import RayCaster
from worlds.raycast_table import RangeTable, load_or_build
from worlds.world import World

# Rasterised worlds kept per process (a warehouse at 5 cm is a few megabytes).
_GRID_CACHE_SIZE = 8
_GRIDS: OrderedDict[str, OccupancyGrid] = OrderedDict()
# Lookup tables kept per process (memory-mapped from the disk cache), by world and bins.
_TABLES: OrderedDict[tuple[str, int], RangeTable] = OrderedDict()


def world_grid(world: World, resolution_m: float) -> OccupancyGrid:
    """The world rasterised at ``resolution_m``, shared by every caller in the process.

    Keyed by what the rasterisation reads (bounds, boxes, resolution), so two equal
    worlds share a grid and an edited world gets its own.
    """
    key = _world_key(world, resolution_m)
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


def _world_key(world: World, resolution_m: float) -> str:
    return hashlib.sha256(
        np.array([*world.bounds, resolution_m], dtype=float).tobytes()
        + np.ascontiguousarray(world.box_array()).tobytes()
    ).hexdigest()


class GridLidar:
    """Noise-free ranges of a lidar on the rasterised world, exact or from the table.

    Args:
        world: The world; rasterised at ``lidar.grid_resolution_m`` (shared, see
            :func:`world_grid`).
        lidar: The lidar: beams, maximum range, ``backend`` (``grid`` or ``table``).
    """

    def __init__(self, world: World, lidar: LidarSpec) -> None:
        self.lidar = lidar
        self.grid = world_grid(world, lidar.grid_resolution_m)
        self.table: RangeTable | None = None
        self._caster = RayCaster(self.grid, lidar)
        self._angles = lidar.angles()
        if lidar.backend == "table":
            key = (_world_key(world, lidar.grid_resolution_m), lidar.table_angle_bins)
            if key not in _TABLES:
                _TABLES[key] = load_or_build(self.grid, lidar.table_angle_bins)
                while len(_TABLES) > _GRID_CACHE_SIZE:
                    _TABLES.popitem(last=False)
            self.table = _TABLES[key]

    def expected_ranges(self, poses: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(N, B)`` ranges (m) for ``(N, 3)`` world poses; ``inf`` for no hit."""
        if self.table is not None:
            return self.table.cast(poses, self.lidar).reshape(len(poses), -1)
        return self._caster.cast(poses)

    def scan_ranges(self, x: float, y: float, yaw: float) -> NDArray[np.float64]:
        """``(B,)`` :meth:`expected_ranges` of one world pose given as floats."""
        if self.table is not None:
            return self.table.cast_one(x, y, yaw, self._angles, self.lidar.max_range_m)
        return self._caster.cast_one(x, y, yaw)
