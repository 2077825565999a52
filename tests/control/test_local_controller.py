"""Local avoidance with a costmap memory: what it remembers steers it, a clear forgets it."""

import math

import numpy as np

from testbed.control.local_controller import AvoidanceConfig, LocalController
from testbed.control.pure_pursuit import PurePursuit, PursuitConfig
from worlds.lidar import Scan
from worlds.robot import RobotSpec

ANGLES = np.linspace(-math.pi, math.pi, 360, endpoint=False)


def box_ahead(x_m: float) -> Scan:
    """A box face ``x_m`` ahead across the path (|y| < 0.5 m), nothing else within range."""
    with np.errstate(divide="ignore"):
        r = x_m / np.cos(ANGLES)
    hit = (np.cos(ANGLES) > 0) & (np.abs(r * np.sin(ANGLES)) < 0.5)
    return Scan(np.where(hit, r, np.inf), ANGLES)


def controller(memory_scans: int) -> LocalController:
    follower = PurePursuit(np.array([[0.0, 0.0], [10.0, 0.0]]), PursuitConfig())
    config = AvoidanceConfig(memory_scans=memory_scans)
    return LocalController(follower, config, RobotSpec().radius_m, 0.1)


def test_a_remembered_obstacle_steers_until_the_memory_is_cleared():
    dropped = Scan(np.full(360, np.nan), ANGLES)  # e.g. a lidar glitch: no beam at all
    start = np.zeros(3)
    for memory, after_glitch in ((2, True), (0, False)):
        local = controller(memory)
        assert local.command(start, 0.0, box_ahead(0.8), start).avoided
        assert local.command(start, 0.1, dropped, start).avoided == after_glitch
    local = controller(2)
    local.command(start, 0.0, box_ahead(0.8), start)
    local.clear()
    assert not local.command(start, 0.1, dropped, start).avoided
