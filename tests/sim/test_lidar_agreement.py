"""PyBullet lidar and the grid ray caster see the same shipped worlds."""

import numpy as np
import pytest
from helpers import random_free_poses

from testbed.sim.simulator import Simulator
from worlds import LidarSpec, OccupancyGrid
from worlds.catalog import resolve_world, shipped_worlds
from worlds.raycast import raycast

GRID_RESOLUTION_M = 0.05
N_POSES = 200


@pytest.mark.parametrize("name", sorted(shipped_worlds()))
def test_pybullet_and_grid_ranges_agree(name):
    world = resolve_world(name)
    grid = OccupancyGrid.from_world(world, GRID_RESOLUTION_M)
    poses = random_free_poses(grid, N_POSES, np.random.default_rng(0))
    spec = LidarSpec(beams=180)
    with Simulator(world, lidar=spec) as sim:
        bullet = sim.expected_ranges(poses)
    grid_ranges = raycast(grid, poses, spec)
    # Both see a return on (almost) the same beams...
    assert np.mean(np.isfinite(bullet) == np.isfinite(grid_ranges)) > 0.99
    both = np.isfinite(bullet) & np.isfinite(grid_ranges)
    diff = np.abs(bullet[both] - grid_ranges[both])
    # ...and at the same distance, up to rasterisation and grazing beams.
    assert np.median(diff) <= 0.05
    assert np.percentile(diff, 95) <= 0.15
