"""A lidar mounted off the robot's centre (``lidar.mount``): the simulator casts from the
lidar's pose, and MCL and ICP-EKF read the end points through the mount, so a mounted
lidar at the robot's pose sees and scores what a centred lidar at the lidar's pose does."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import ell_world

from testbed.localisation.config import MCLConfig
from testbed.localisation.icp_ekf import IcpEkfConfig, IcpEkfLocaliser
from testbed.localisation.mcl import MonteCarloLocalizer
from testbed.sim.simulator import Simulator
from worlds import LidarSpec
from worlds.grid import OccupancyGrid
from worlds.lidar import Scan
from worlds.se2 import compose

MOUNT = (0.2, 0.0, math.pi / 2)  # 0.2 m forward, turned 90 degrees left
POSE = np.array([4.0, 4.0, 0.3])


@pytest.fixture(scope="module")
def world():
    return ell_world()


def _lidar(mount=(0.0, 0.0, 0.0)):
    return LidarSpec(beams=90, max_range_m=12.0, backend="grid", mount=mount)


def test_the_default_mount_is_the_centre_and_leaves_points_as_they_are():
    lidar = LidarSpec()
    points = np.array([[1.0, 2.0]])
    assert lidar.mount == (0.0, 0.0, 0.0) and not lidar.mounted
    assert lidar.to_base(points) is points
    np.testing.assert_allclose(_lidar(MOUNT).to_base(points), [[0.2 - 2.0, 1.0]], atol=1e-15)


def test_the_simulator_casts_from_the_mounted_lidar(world):
    with (
        Simulator(world, lidar=_lidar(MOUNT), seed=2) as a,
        Simulator(world, lidar=_lidar(), seed=2) as b,
    ):
        a.reset(POSE)
        sensor = compose(POSE, MOUNT).reshape(3)
        b.reset(sensor)
        mounted, centred = a.scan(), b.scan()
    # The same rays from the same place with the same noise draws: the same ranges.
    np.testing.assert_allclose(mounted.ranges_m, centred.ranges_m, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mounted.pose_world, sensor, atol=1e-15)


def test_mcl_scores_a_mounted_scan_at_the_robot_as_a_centred_one_at_the_lidar(world):
    grid = OccupancyGrid.from_world(world, 0.05)
    with Simulator(world, lidar=_lidar(), seed=1) as sim:
        sim.reset(compose(POSE, MOUNT).reshape(3))
        scan = sim.scan()
    cfg = MCLConfig(min_particles=100, max_particles=100)
    mounted = MonteCarloLocalizer(grid, _lidar(MOUNT), cfg, rng=np.random.default_rng(0))
    centred = MonteCarloLocalizer(grid, _lidar(), cfg, rng=np.random.default_rng(0))
    offsets = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.4]])
    robots = compose(POSE, offsets)
    lidars = compose(robots, MOUNT)
    got = mounted.log_likelihoods(robots, scan)
    want = centred.log_likelihoods(lidars, scan)
    # The end points land in the same cells (rounding of one composition against another).
    np.testing.assert_allclose(got, want, rtol=1e-9)
    assert got[0] > got[1] and got[0] > got[2]  # the true pose scores best
    # Read as if centred, the same scan at the true robot pose scores far worse.
    assert centred.log_likelihoods(POSE, scan)[0] < got[0] - 50.0


def test_icp_ekf_tracks_with_a_mounted_lidar(world):
    grid = OccupancyGrid.from_world(world, 0.05)
    with Simulator(world, lidar=_lidar(MOUNT), seed=3) as sim:
        sim.reset(POSE)
        scan = sim.scan()
    start = POSE + np.array([0.15, -0.1, 0.05])
    errors = []
    for lidar in (_lidar(MOUNT), _lidar()):
        ekf = IcpEkfLocaliser(grid, lidar, IcpEkfConfig(update_min_d=0.0, update_min_a=0.0))
        ekf.reset(start, np.diag([0.04, 0.04, 0.01]))
        ekf.update_odometry(np.zeros(3))
        assert ekf.update_scan(Scan(scan.ranges_m, scan.angles_rad))
        est, _ = ekf.estimate()
        errors.append((np.hypot(*(est[:2] - POSE[:2])), abs(est[2] - POSE[2])))
    # Through the mount the registration finds the pose; read as centred it cannot.
    assert errors[0][0] < 0.02 and errors[0][1] < 0.01
    assert errors[1][0] > 0.1
