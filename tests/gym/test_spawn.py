"""Spawn cells: clear of obstacles and of a real map's unknown space."""

import numpy as np
from helpers import box_world, building_grid
from scipy.spatial import cKDTree

from testbed.gym.spawn import world_assets

CLEARANCE_M = 0.5


def test_spawn_cells_keep_the_clearance_from_unknown_space_too():
    grid = building_grid()  # room B's top side is open to unknown space
    assets = world_assets(grid.to_world("building"), grid.resolution_m, CLEARANCE_M)
    unknown = assets.grid.cell_centers()[assets.grid.unknown]
    occupied = assets.grid.cell_centers()[assets.grid.occupied]
    spawn = assets.spawn_xy
    assert len(spawn) > 0 and len(unknown) > 0
    assert np.all(assets.grid.values_at(spawn) == 0)  # free cells only
    assert cKDTree(unknown).query(spawn)[0].min() >= CLEARANCE_M - 1e-9
    assert cKDTree(occupied).query(spawn)[0].min() >= CLEARANCE_M - 1e-9
    # Without the unknown space the frontier side would offer cells closer than that.
    free = assets.grid.cell_centers()[assets.grid.free]
    near_frontier = cKDTree(unknown).query(free)[0] < CLEARANCE_M
    far_from_walls = cKDTree(occupied).query(free)[0] >= CLEARANCE_M
    assert np.any(near_frontier & far_from_walls)


def test_a_world_object_is_built_once_per_process_too():
    world = box_world()
    assets = world_assets(world, 0.05, CLEARANCE_M)
    assert world_assets(world, 0.05, CLEARANCE_M) is assets
    assert world_assets(world, 0.1, CLEARANCE_M) is not assets  # another resolution
    other = world_assets(box_world(), 0.05, CLEARANCE_M)  # an equal world of its own
    assert other is not assets and other.world is not world
    np.testing.assert_array_equal(other.spawn_xy, assets.spawn_xy)
