"""The ICP-EKF localiser: point-to-line registration to the map, its covariance, the filter."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import box_world, ell_world, exact_ranges, room_walls

from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.icp_ekf import (
    DistanceMap,
    IcpEkfConfig,
    IcpEkfLocaliser,
    register_scan,
)
from testbed.localisation.protocol import Localiser
from worlds import LidarSpec, OccupancyGrid, Scan
from worlds.config import from_mapping
from worlds.errors import InputError
from worlds.world import World

ANGLES = np.linspace(-np.pi, np.pi, 360, endpoint=False)
CFG = IcpEkfConfig()


def _points(world, pose, max_range_m=12.0):
    r = exact_ranges(world, np.asarray(pose)[None], ANGLES, max_range_m)[0]
    ok = np.isfinite(r)
    return np.column_stack([r[ok] * np.cos(ANGLES[ok]), r[ok] * np.sin(ANGLES[ok])])


@pytest.mark.parametrize("offset", [(0.15, -0.1, 0.05), (-0.2, 0.2, -0.08)])
def test_registration_recovers_an_offset_pose(offset):
    world = box_world()
    dmap = DistanceMap.from_grid(OccupancyGrid.from_world(world, 0.05), 1.0)
    truth = np.array([4.0, 4.0, 0.3])
    match = register_scan(dmap, _points(world, truth), truth + np.array(offset), CFG)
    # The map is rasterised at 5 cm: the walls of the distance field are within a cell.
    assert np.hypot(*(match.pose[:2] - truth[:2])) < 0.01
    assert abs(match.pose[2] - truth[2]) < np.radians(0.3)
    assert match.inliers > 300


def test_covariance_is_large_only_along_a_featureless_corridor():
    # A 40 m corridor 3 m wide seen with a 6 m lidar: the walls fix y and yaw, not x.
    world = World(name="corridor", bounds=(0.0, 0.0, 40.0, 3.0), obstacles=room_walls(40.0, 3.0))
    dmap = DistanceMap.from_grid(OccupancyGrid.from_world(world, 0.05), 1.0)
    truth = np.array([20.0, 1.5, 0.0])
    match = register_scan(dmap, _points(world, truth, 6.0), truth + np.array([0.1, 0.1, 0.02]), CFG)
    std = np.sqrt(np.diag(match.cov))
    assert abs(match.pose[1] - truth[1]) < 0.01 and abs(match.pose[2]) < np.radians(0.3)
    assert std[0] > 100.0 * std[1]  # along the corridor: unconstrained
    assert std[1] < 0.05


def test_the_filter_follows_odometry_and_corrects_with_scans():
    world = box_world()
    grid = OccupancyGrid.from_world(world, 0.05)
    loc = IcpEkfLocaliser(grid, LidarSpec(), CFG)
    assert isinstance(loc, Localiser)
    start = np.array([2.0, 4.0, 0.0])
    loc.reset(start + np.array([0.2, -0.15, 0.05]), np.diag([0.04, 0.04, 0.01]))
    loc.update_odometry([0.0, 0.0, 0.0])
    assert not loc.update_scan(Scan(np.full(360, np.inf), ANGLES))  # has not moved
    truth = start + np.array([1.0, 0.0, 0.0])
    loc.update_odometry([1.0, 0.0, 0.0])
    ranges = exact_ranges(world, truth[None], ANGLES, 30.0)[0]
    assert loc.update_scan(Scan(ranges, ANGLES))
    mean, cov = loc.estimate()
    # The initial 0.25 m error is corrected by one scan, and the covariance shrinks.
    assert np.hypot(*(mean[:2] - truth[:2])) < 0.02 and loc.accepted == 1
    assert np.all(np.diag(cov) < [0.04, 0.04, 0.01])


def test_a_closed_loop_run_tracks_and_repeats(tmp_path):
    config = ExperimentConfig(
        world=str(ell_world().save(tmp_path / "ell.yaml")),
        seed=3,
        lidar=LidarSpec(beams=90, max_range_m=12.0, range_noise_std_m=0.02),
        localiser={"name": "icp_ekf"},
    )
    first = run_experiment(config)
    assert first.outcome == "reached" and first.summary().ape_rmse_m < 0.1
    assert np.all(first.n_particles == 0)
    np.testing.assert_array_equal(run_experiment(config).pose_est, first.pose_est)


def test_bad_config_names_the_field():
    with pytest.raises(InputError, match=r"icp_ekf\.max_dist_m"):
        from_mapping(ExperimentConfig, {"icp_ekf": {"max_dist_m": 0}})


def test_an_empty_map_is_refused():
    empty = OccupancyGrid.from_world(World(name="e", bounds=(0.0, 0.0, 5.0, 5.0)), 0.1)
    with pytest.raises(InputError, match="no occupied cells"):
        IcpEkfLocaliser(empty, LidarSpec())
