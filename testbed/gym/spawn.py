"""Where episodes start and end: a world's shared assets and seeded start/goal sampling."""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from worlds.catalog import resolve_world
from worlds.errors import InputError
from worlds.grid import OCCUPIED, OccupancyGrid
from worlds.records import frozen_array
from worlds.world import World

# Goal candidates drawn at once by :func:`sample_start_goal` before it falls back to
# measuring every spawn cell.
GOAL_DRAWS = 64
# Worlds given by name, and World objects, whose assets are kept per process (each).
_ASSET_CACHE_SIZE = 8
_WORLD_ASSETS: OrderedDict[tuple[int, float, float], WorldAssets] = OrderedDict()


@dataclass(frozen=True, eq=False)
class WorldAssets:
    """What every environment on one world shares: the world, its map, its spawn cells.

    Args:
        world: The world.
        grid: Its occupancy grid (the robot's map), distance field computed.
        spawn_xy: ``(M, 2)`` world centres of the cells random starts and goals are drawn
            from: the largest 8-connected region of free cells with at least the spawn
            clearance from every occupied and every unknown cell (empty if no cell has it).
    """

    world: World
    grid: OccupancyGrid
    spawn_xy: NDArray[np.float64]


def world_assets(world: str | Path | World, resolution_m: float, clearance_m: float) -> WorldAssets:
    """The world, its grid and its spawn cells; cached per process, so every env on one
    world (and every worker forked after the first) shares them.

    Args:
        world: A name, generator spec or YAML path (for
            :func:`~worlds.catalog.resolve_world`; cached, so a file edited while the
            process runs is not re-read), or a :class:`~worlds.world.World` (cached by
            identity: worlds are immutable).
        resolution_m: Grid cell size (m).
        clearance_m: Least distance of a spawn cell's centre to an occupied or unknown cell's (m).

    Raises:
        InputError: An unknown world.
    """
    if isinstance(world, World):
        key = (id(world), float(resolution_m), float(clearance_m))
        assets = _WORLD_ASSETS.get(key)
        if assets is None:  # the cached assets hold the world, so its id stays its own
            assets = _WORLD_ASSETS[key] = _build_assets(world, resolution_m, clearance_m)
            while len(_WORLD_ASSETS) > _ASSET_CACHE_SIZE:
                _WORLD_ASSETS.popitem(last=False)
        else:
            _WORLD_ASSETS.move_to_end(key)
        return assets
    return _cached_assets(str(world), float(resolution_m), float(clearance_m))


@lru_cache(maxsize=_ASSET_CACHE_SIZE)
def _cached_assets(spec: str, resolution_m: float, clearance_m: float) -> WorldAssets:
    return _build_assets(resolve_world(spec), resolution_m, clearance_m)


def _build_assets(world: World, resolution_m: float, clearance_m: float) -> WorldAssets:
    grid = OccupancyGrid.from_world(world, resolution_m)
    clear = (_solid_distance_m(grid) >= clearance_m) & grid.free
    labels, n = ndimage.label(clear, structure=np.ones((3, 3), bool))
    # No clear cell at all leaves no spawn cells; episodes then need start and goal options.
    largest = 1 + int(np.argmax(np.bincount(labels.ravel())[1:])) if n else -1
    iy, ix = np.nonzero(labels == largest)
    spawn = grid.cell_to_world(np.column_stack([ix, iy]))
    # The last row and column of cells may overhang the bounds.
    spawn = spawn[_inside_bounds(world, spawn)]
    return WorldAssets(world, grid, frozen_array(spawn))


def _solid_distance_m(grid: OccupancyGrid) -> NDArray[np.float64]:
    """``(H, W)`` metres from each cell centre to the nearest occupied or unknown cell's: a
    real map's unknown space is kept at the spawn clearance like an obstacle."""
    if not grid.unknown.any():
        return grid.distance_field
    cells = np.where(grid.unknown, OCCUPIED, grid.cells).astype(np.int8)
    return OccupancyGrid(cells, grid.resolution_m, grid.origin).distance_field


def _inside_bounds(world: World, points_xy: NDArray[np.float64]) -> NDArray[np.bool_]:
    """``(N,)`` whether ``(N, 2)`` points lie inside the world's bounds (edges included)."""
    x0, y0, x1, y1 = world.bounds
    x, y = points_xy[:, 0], points_xy[:, 1]
    return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def sample_start_goal(
    spawn_xy: NDArray[np.float64],
    min_distance_m: float,
    rng: np.random.Generator,
    start: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A random start pose and goal position from spawn cells.

    Args:
        spawn_xy: ``(M, 2)`` candidate positions, world frame (m).
        min_distance_m: Least start-to-goal distance (m).
        rng: The only source of randomness.
        start: ``(3,)`` a given start pose; only the goal is drawn then.

    Returns:
        ``(3,)`` start ``(x, y, yaw)`` (drawn: a spawn cell, uniform yaw), and ``(2,)``
        goal ``(x, y)``, uniform over the spawn cells ``min_distance_m`` from the start.

    Raises:
        InputError: No spawn cells, or none ``min_distance_m`` from the start.
    """
    if len(spawn_xy) == 0:
        raise InputError(
            "no free cell is spawn_clearance_m from every obstacle",
            field="env.spawn_clearance_m",
            hint="lower spawn_clearance_m or give start and goal in the reset options",
        )
    if start is None:
        start_xy = spawn_xy[rng.integers(len(spawn_xy))]
        start = np.array([start_xy[0], start_xy[1], rng.uniform(-math.pi, math.pi)])
    start_xy = start[:2]
    # Rejection sampling: the first of a few uniform draws that is far enough is uniform
    # over the far cells, without measuring the distance to all of them (~1e5 cells).
    drawn = spawn_xy[rng.integers(len(spawn_xy), size=GOAL_DRAWS)]
    far = np.flatnonzero(np.hypot(*(drawn - start_xy).T) >= min_distance_m)
    if len(far):
        goal = drawn[far[0]]
    else:
        far = np.flatnonzero(np.hypot(*(spawn_xy - start_xy).T) >= min_distance_m)
        if len(far) == 0:
            raise InputError(
                f"no spawn cell is {min_distance_m} m from the start",
                field="env.min_goal_distance_m",
                hint="lower min_goal_distance_m or use a larger world",
            )
        goal = spawn_xy[far[rng.integers(len(far))]]
    return np.array(start, dtype=float), np.array(goal, dtype=float)
