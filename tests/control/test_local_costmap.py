"""The rolling local costmap: clearance from the current scan's end points, robot frame."""

import math

import numpy as np
import pytest

from testbed.control.local_costmap import LocalCostmap, ScanMemory
from worlds.lidar import LidarSpec, Scan

CELL_M = 0.05
# The clearance is conservative by at most a cell diagonal plus half of one.
TOL_M = 1.5 * math.sqrt(2.0) * CELL_M


def wall_scan(x_m: float, beams: int = 360) -> Scan:
    """A scan of an infinite wall at ``x = x_m`` in front of the robot; no return behind."""
    angles = np.linspace(-math.pi, math.pi, beams, endpoint=False)
    with np.errstate(divide="ignore"):
        ranges = np.where(np.cos(angles) > 0.05, x_m / np.cos(angles), np.inf)
    return Scan(ranges, angles)


def test_clearance_is_the_distance_to_the_wall_and_never_more():
    cm = LocalCostmap(wall_scan(2.0), window_m=3.0, resolution_m=CELL_M)
    points = np.array([[0.0, 0.0], [1.0, 0.5], [1.5, -0.3], [-1.0, 0.0]])
    expected = 2.0 - points[:, 0]
    got = cm.clearance(points)
    assert np.all(got <= expected + 1e-9)
    np.testing.assert_allclose(got, expected, atol=TOL_M)


def test_outside_the_window_and_without_returns_it_is_free():
    cm = LocalCostmap(wall_scan(2.0), window_m=1.0, resolution_m=CELL_M)
    assert cm.n_obstacles == 0  # the wall is beyond the 1 m window
    assert np.all(np.isinf(cm.clearance(np.zeros((3, 2)))))
    near = LocalCostmap(wall_scan(0.8), window_m=1.0, resolution_m=CELL_M)
    assert np.isinf(near.clearance(np.array([5.0, 0.0])))
    assert near.clearance(np.zeros(2)) < 0.8 + 1e-9


@pytest.mark.numerics
def test_few_queries_by_brute_force_give_the_distance_transforms_clearance():
    # Both take the square root of the same whole squared cell distance, then the same
    # product and difference (equal today); relative 1e-12 (absolute 1e-12 m, for the
    # clearances floored at 0) bounds whatever rounding another build of scipy's
    # transform or the compiled loop gives them. inf outside the window: exactly.
    rng = np.random.default_rng(0)
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    for _ in range(5):
        ranges = np.where(rng.random(360) < 0.2, np.inf, rng.uniform(0.2, 4.0, 360))
        scan = Scan(ranges, angles)
        points = rng.uniform(-3.5, 3.5, (16, 2))
        brute = LocalCostmap(scan, 3.0, CELL_M).clearance(points)
        full = LocalCostmap(scan, 3.0, CELL_M)
        full.clearance_grid  # noqa: B018 (builds the transform: every query reads it)
        np.testing.assert_allclose(brute, full.clearance(points), rtol=1e-12, atol=1e-12)
        assert np.isfinite(brute).any()


def test_memory_moves_earlier_points_by_odometry_and_keeps_what_is_hidden():
    from testbed.control.local_costmap import ScanMemory

    memory = ScanMemory(scans=2, clear_margin_m=0.1)
    assert len(memory.update(wall_scan(2.0), np.zeros(3))) == 0
    # 0.5 m on, a closer wall at 1 m hides the first one, now 1.5 m ahead.
    kept = memory.update(wall_scan(1.0), np.array([0.5, 0.0, 0.0]))
    assert len(kept) > 50
    np.testing.assert_allclose(kept[:, 0], 1.5, atol=1e-9)
    costmap = LocalCostmap(wall_scan(1.0), 3.0, CELL_M, remembered=kept)
    assert costmap.n_obstacles > LocalCostmap(wall_scan(1.0), 3.0, CELL_M).n_obstacles


def test_free_rays_clear_remembered_points_and_a_recovery_clears_all():
    from testbed.control.local_costmap import ScanMemory

    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    nothing = Scan(np.full(360, np.inf), angles)
    memory = ScanMemory(scans=3, clear_margin_m=0.1)
    memory.update(wall_scan(2.0), np.zeros(3))
    assert len(memory.update(nothing, np.zeros(3))) == 0  # the wall went away
    assert len(memory.update(nothing, np.zeros(3))) == 0  # and is forgotten
    dropped = Scan(np.full(360, np.nan), angles)
    memory.update(wall_scan(2.0), np.zeros(3))
    assert len(memory.update(dropped, np.zeros(3))) > 50  # dropped beams clear nothing
    memory.clear()
    assert len(memory.update(dropped, np.zeros(3))) == 0


# A lidar 0.2 m forward of the robot's centre, turned 90 deg to its left.
MOUNTED = LidarSpec(mount=(0.2, 0.0, math.pi / 2))


def mounted_wall_scan(x_m: float, beams: int = 360) -> Scan:
    """The scan of a wall at ``x = x_m`` (robot frame) from the lidar :data:`MOUNTED`: in
    the lidar's frame the wall is at ``y = -(x_m - 0.2)``."""
    angles = np.linspace(-math.pi, math.pi, beams, endpoint=False)
    with np.errstate(divide="ignore"):
        ranges = np.where(-np.sin(angles) > 0.05, (x_m - 0.2) / -np.sin(angles), np.inf)
    return Scan(ranges, angles)


def test_a_mounted_lidars_points_are_placed_on_the_robot_where_it_sits():
    scan = mounted_wall_scan(1.0)
    placed = LocalCostmap(scan, 3.0, CELL_M, lidar=MOUNTED)
    origin = np.zeros((1, 2))
    assert placed.clearance(origin)[0] == pytest.approx(1.0, abs=TOL_M)
    assert placed.clearance(origin)[0] == pytest.approx(
        LocalCostmap(wall_scan(1.0), 3.0, CELL_M).clearance(origin)[0], abs=CELL_M
    )
    # Read as if the lidar sat at the centre facing forward, the wall is 0.8 m to the right.
    unmounted = LocalCostmap(scan, 3.0, CELL_M)
    assert unmounted.clearance(np.array([[0.0, -0.8]]))[0] < TOL_M


def test_a_mounted_lidars_free_beams_clear_the_remembered_points_they_pass():
    memory = ScanMemory(scans=3, clear_margin_m=0.1, lidar=MOUNTED)
    odom = np.zeros(3)
    memory.update(mounted_wall_scan(1.0), odom)  # remembers the wall at x = 1 m
    assert len(memory.update(mounted_wall_scan(1.0), odom))  # still there: the same wall
    assert len(memory.update(mounted_wall_scan(3.0), odom)) == 0  # beams now pass it
