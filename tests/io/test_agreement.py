"""Scan-to-map agreement: the share of end points near the map's walls, and when a run has
lost the map (low agreement for long enough while driving)."""

from __future__ import annotations

import numpy as np
from helpers import box_world

from testbed.experiments.spec import ExperimentConfig
from testbed.io.agreement import LOST_AGREEMENT, _lost_at, scan_agreement
from testbed.sim.simulator import Simulator
from worlds import LidarSpec
from worlds.grid import OccupancyGrid


def test_a_scan_agrees_at_its_pose_and_not_a_metre_off():
    world = box_world()
    grid = OccupancyGrid.from_world(world, 0.05)
    config = ExperimentConfig(lidar=LidarSpec(beams=90, max_range_m=12.0, backend="grid"))
    pose = np.array([4.0, 4.0, 0.3])
    with Simulator(world, lidar=config.lidar, seed=0) as sim:
        sim.reset(pose)
        scan = sim.scan(1.0)
    poses = pose + np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    a = scan_agreement([scan] * 3, poses, np.zeros((3, 3)), grid, config)
    assert a.share[0] > 0.95 and a.share[1] < 0.5 and a.share[2] < 0.5
    assert a.log_likelihood[0] > a.log_likelihood[1] and a.log_likelihood[0] > a.log_likelihood[2]
    assert a.outcome == "tracked"  # three scans at one stamp: no stretch of time


def test_a_lost_map_needs_time_and_travel():
    t = np.arange(0.0, 20.0, 0.5)
    share = np.where((t >= 6.0) & (t < 14.0), LOST_AGREEMENT / 2, 0.9)
    driving = t * 0.5  # 0.5 m/s
    standing = np.where(t < 6.0, t * 0.5, 3.0)  # stops where the agreement drops
    assert _lost_at(t, driving, share) == 6.0
    assert _lost_at(t, standing, share) is None
    short = np.where((t >= 6.0) & (t < 9.0), LOST_AGREEMENT / 2, 0.9)
    assert _lost_at(t, driving, short) is None
