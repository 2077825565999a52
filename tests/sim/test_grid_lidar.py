"""The simulator's grid lidar backend: agreement with PyBullet, the Scan contract, sharing."""

import dataclasses

import numpy as np
import pytest
from helpers import box_world, random_free_poses

from testbed.experiments.spec import ExperimentConfig
from testbed.sim.grid_lidar import world_grid
from testbed.sim.simulator import Simulator
from worlds import InputError, LidarSpec, OccupancyGrid
from worlds.catalog import resolve_world, shipped_worlds
from worlds.config import from_mapping

N_POSES = 150
PYBULLET = LidarSpec(beams=180, max_range_m=20.0)
GRID = dataclasses.replace(PYBULLET, backend="grid")


def agreement(bullet: np.ndarray, grid: np.ndarray) -> tuple[float, float, float]:
    """Hit agreement (share of beams both or neither see a return on), median and p95
    of |dr| over the beams both see."""
    hits = float(np.mean(np.isfinite(bullet) == np.isfinite(grid)))
    both = np.isfinite(bullet) & np.isfinite(grid)
    diff = np.abs(bullet[both] - grid[both])
    return hits, float(np.median(diff)), float(np.percentile(diff, 95))


@pytest.mark.parametrize("name", sorted(shipped_worlds()))
def test_grid_backend_agrees_with_pybullet_on_every_shipped_world(name):
    world = resolve_world(name)
    poses = random_free_poses(
        OccupancyGrid.from_world(world, 0.05), N_POSES, np.random.default_rng(1)
    )
    with Simulator(world, lidar=PYBULLET) as a, Simulator(world, lidar=GRID) as b:
        hits, median, p95 = agreement(a.expected_ranges(poses), b.expected_ranges(poses))
    assert hits > 0.99
    # Rasterisation at 5 cm: faces move by at most half a cell, grazing beams more.
    assert median <= 0.05
    assert p95 <= 0.15


def test_grid_scans_keep_the_noise_stream_and_the_scan_contract():
    lidar = dataclasses.replace(GRID, dropout_prob=0.1)
    world = box_world()
    with Simulator(world, lidar=lidar, seed=4) as a, Simulator(world, lidar=lidar, seed=4) as b:
        start = np.array([5.0, 4.0, 0.3])
        a.reset(start)
        b.reset(start)
        first, again = a.scan(stamp_s=1.5), b.scan(stamp_s=1.5)
        exact = a.expected_ranges(start)[0]
    np.testing.assert_array_equal(first.ranges_m, again.ranges_m)  # one seed, one scan
    np.testing.assert_array_equal(first.angles_rad, lidar.angles())
    np.testing.assert_array_equal(first.pose_world, start)
    assert first.stamp_s == 1.5
    assert np.isnan(first.ranges_m).any()  # dropouts as nan
    seen = np.isfinite(first.ranges_m)
    # Noise of 2 cm around the exact grid ranges.
    assert np.max(np.abs(first.ranges_m[seen] - exact[seen])) < 0.2
    assert np.std(first.ranges_m[seen] - exact[seen]) == pytest.approx(0.02, rel=0.3)


def test_grid_backend_reads_zero_inside_an_obstacle_like_pybullet():
    world = box_world()
    inside = np.array([[3.0, 2.0, 0.0]])  # in the shelf
    with Simulator(world, lidar=PYBULLET) as a, Simulator(world, lidar=GRID) as b:
        np.testing.assert_array_equal(a.expected_ranges(inside), 0.0)
        np.testing.assert_array_equal(b.expected_ranges(inside), 0.0)


def test_simulators_share_one_rasterised_world():
    world = box_world()
    assert world_grid(world, 0.05) is world_grid(box_world(), 0.05)
    assert world_grid(world, 0.05) is not world_grid(world, 0.1)


def test_the_spec_selects_the_backend_and_names_a_bad_one():
    config = from_mapping(ExperimentConfig, {"lidar": {"backend": "grid"}})
    assert config.lidar.backend == "grid"
    assert ExperimentConfig().lidar.backend == "pybullet"
    with pytest.raises(InputError, match=r"lidar\.backend"):
        from_mapping(ExperimentConfig, {"lidar": {"backend": "gazebo"}})


def test_table_backend_is_close_to_the_grid_backend(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    world = resolve_world("warehouse")
    table = dataclasses.replace(GRID, backend="table", grid_resolution_m=0.1, max_range_m=12.0)
    exact = dataclasses.replace(table, backend="grid")
    poses = random_free_poses(world_grid(world, 0.1), 100, np.random.default_rng(2))
    with Simulator(world, lidar=exact) as a, Simulator(world, lidar=table) as b:
        hits, median, p95 = agreement(a.expected_ranges(poses), b.expected_ranges(poses))
        b.reset(poses[0])
        assert b.scan().ranges_m.shape == (GRID.beams,)
    assert list((tmp_path / "risk-aware-testbed" / "range-tables").glob("*.npy"))
    assert hits > 0.98
    assert median <= 0.05
    assert p95 <= 0.3  # at 0.1 m: a cell across the ray is 0.1 m
