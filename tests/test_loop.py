"""The one closed loop: following a path on truth, on a biased estimate, into walls, on MCL."""

import math

import numpy as np
import pytest
from helpers import box_world, open_world

from testbed.control.local_controller import AvoidanceConfig, LocalController
from testbed.control.pure_pursuit import PurePursuit, PursuitConfig
from testbed.control.recoveries import BEHAVIOURS, Recoveries, RecoveryConfig
from testbed.experiments.runner import localiser_rng
from testbed.localisation.config import MCLConfig
from testbed.localisation.mcl import MonteCarloLocalizer
from testbed.localisation.registry import MclLocaliser
from testbed.loop import ClosedLoop, LoopStep, follow_path
from testbed.sim.simulator import Simulator
from worlds import LidarSpec, OccupancyGrid
from worlds.robot import RobotSpec

CFG = PursuitConfig()
DT_S = 0.1
# The brief's bounds: lateral deviation on a straight line, cross-track on an L.
STRAIGHT_LATERAL_TOL_M = 0.05
L_CROSS_TRACK_TOL_M = 0.3
# Where a robot steered on a biased estimate settles: the bias, to this tolerance (m).
BIAS_TOL_M = 0.02
# MCL on the box world with a 90-beam 12 m lidar tracks to a few cm.
MCL_TRACKING_TOL_M = 0.15

# In box_world: from the west end of the clear line y = 4 east, then north past the shelf.
L_PATH = np.array([[1.0, 4.0], [8.5, 4.0], [8.5, 7.0]])


def cross_track(path_xy: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Distance from each ``(M, 2)`` point to the polyline, computed independently."""
    a, d = path_xy[:-1], np.diff(path_xy, axis=0)
    t = np.clip(np.einsum("mkj,kj->mk", xy[:, None, :] - a[None], d) / (d * d).sum(1), 0.0, 1.0)
    closest = a[None] + t[..., None] * d[None]
    return np.linalg.norm(closest - xy[:, None, :], axis=2).min(axis=1)


class Biased:
    """A localiser that reports the true pose plus a fixed offset (it reads the simulator)."""

    def __init__(self, sim: Simulator, bias: np.ndarray) -> None:
        self.sim, self.bias = sim, bias

    def reset(self, pose, cov) -> None:
        pass

    def update_odometry(self, odom_pose) -> None:
        pass

    def update_scan(self, scan) -> bool:
        return True

    def estimate(self):
        return self.sim.pose + self.bias, np.zeros((3, 3))


def drive(
    sim, start, path, config=CFG, localiser=None, stop_on_collision=True, avoid=None, **kwargs
):
    """Follow ``path`` from ``start``; the steps (reset included), progress and outcome.

    ``avoid`` (an :class:`AvoidanceConfig`) adds local avoidance; ``kwargs`` go to
    :func:`follow_path`.
    """
    loop = ClosedLoop(sim, DT_S, localiser)
    follower = PurePursuit(path, config)
    if avoid is not None:
        kwargs["avoidance"] = LocalController(follower, avoid, RobotSpec().radius_m, DT_S)
    first = loop.reset(start, np.diag([0.01, 0.01, 0.0025]), seed=0)
    steps: list[LoopStep] = [first]
    progress = [0.0]

    def on_step(step: LoopStep) -> None:
        steps.append(step)
        progress.append(follower.progress_m)

    max_steps = math.ceil(config.max_time_s / DT_S - 1e-9)
    outcome = follow_path(loop, follower, first, max_steps, on_step, stop_on_collision, **kwargs)
    true = np.array([s.pose_true for s in steps])
    est = np.array([s.estimate for s in steps])
    return outcome, steps, true, est, np.array(progress)


@pytest.fixture
def open_sim():
    with Simulator(open_world()) as s:
        yield s


@pytest.fixture
def box_sim():
    with Simulator(box_world()) as s:
        yield s


BOX_MCL_LIDAR = LidarSpec(beams=90, max_range_m=12.0)


def box_mcl() -> MclLocaliser:
    """A small MCL (200-300 particles) on box_world's 5 cm grid, seed 0."""
    grid = OccupancyGrid.from_world(box_world(), 0.05)
    config = MCLConfig(min_particles=200, max_particles=300)
    return MclLocaliser(MonteCarloLocalizer(grid, BOX_MCL_LIDAR, config, rng=localiser_rng(0)))


def test_straight_path_from_ground_truth(open_sim):
    goal = np.array([10.0, 5.0])
    outcome, steps, true, est, progress = drive(open_sim, [1.0, 5.0, 0.05], [[1.0, 5.0], goal])
    assert outcome == "reached"
    assert np.linalg.norm(true[-1, :2] - goal) <= CFG.goal_tolerance_m
    assert np.abs(true[:, 1] - 5.0).max() < STRAIGHT_LATERAL_TOL_M
    assert np.all(np.diff(progress) >= 0.0)
    np.testing.assert_array_equal(true, est)  # ground truth: the estimate is the truth
    assert all(np.all(s.cov == 0.0) for s in steps)
    np.testing.assert_allclose([s.t_s for s in steps], DT_S * np.arange(len(steps)))
    # About 9 m at 0.5 m/s, with the slow-down at the end.
    assert 18.0 < steps[-1].t_s < 21.0


def test_l_shaped_path_in_box_world(box_sim):
    outcome, steps, true, _, _ = drive(box_sim, [1.0, 4.0, 0.0], L_PATH)
    assert outcome == "reached"
    assert not any(s.collided for s in steps)
    assert cross_track(L_PATH, true[:, :2]).max() < L_CROSS_TRACK_TOL_M


def test_starts_by_turning_round_then_follows(open_sim):
    outcome, _, true, _, _ = drive(open_sim, [1.0, 5.0, math.pi], [[1.0, 5.0], [6.0, 5.0]])
    assert outcome == "reached"
    # The first command turns on the spot: the position stays, the heading changes.
    np.testing.assert_allclose(true[1, :2], true[0, :2], atol=1e-12)
    assert abs(true[1, 2] - true[0, 2]) > 0.0


def test_biased_estimate_offsets_the_true_trajectory(open_sim):
    # The estimate is 0.3 m east of the truth; the follower puts the estimate on the
    # path x = 5, so the true robot runs 0.3 m west of it.
    bias = np.array([0.3, 0.0, 0.0])
    path = [[5.0, 1.0], [5.0, 8.0]]
    outcome, steps, true, est, _ = drive(
        open_sim, [5.0, 1.0, math.pi / 2.0], path, localiser=Biased(open_sim, bias)
    )
    assert outcome == "reached"
    np.testing.assert_allclose(est - true, np.tile(bias, (len(steps), 1)), atol=1e-12)
    settled = true[true[:, 1] > 4.0]
    np.testing.assert_allclose(settled[:, 0], 5.0 - bias[0], atol=BIAS_TOL_M)


def test_path_into_a_wall_collides(box_sim):
    # The east wall's inner face is at x = 9.8; the robot (radius 0.25) stops at 9.55.
    outcome, steps, true, _, _ = drive(box_sim, [8.0, 4.0, 0.0], [[8.0, 4.0], [9.9, 4.0]])
    assert outcome == "collided"
    assert [s.collided for s in steps].count(True) == 1 and steps[-1].collided
    assert 9.5 < true[-1, 0] < 9.55


def test_blocked_robot_ends_stuck(box_sim):
    cfg = PursuitConfig(stuck_time_s=3.0)
    path = [[9.54, 4.0], [11.0, 4.0]]  # 0.01 m from the wall, the path goes through it
    outcome, steps, _, _, _ = drive(box_sim, [9.54, 4.0, 0.0], path, cfg, stop_on_collision=False)
    assert outcome == "stuck"
    assert all(s.collided for s in steps[1:])  # every step was blocked
    assert steps[-1].t_s == pytest.approx(cfg.stuck_time_s)


def test_time_limit(open_sim):
    cfg = PursuitConfig(max_time_s=2.0)
    outcome, steps, true, _, _ = drive(open_sim, [1.0, 5.0, 0.0], [[1.0, 5.0], [20.0, 5.0]], cfg)
    assert outcome == "timed_out"
    assert len(steps) == 21  # the start and 20 steps
    assert true[-1, 0] == pytest.approx(1.0 + 2.0 * CFG.max_speed_mps)


def test_mcl_estimate_is_carried_forward_between_updates():
    mcl = box_mcl()
    with Simulator(box_world(), BOX_MCL_LIDAR) as sim:
        outcome, steps, true, est, _ = drive(sim, [1.0, 4.0, 0.0], L_PATH, localiser=mcl)
    assert outcome == "reached"
    assert np.hypot(*(est[:, :2] - true[:, :2]).T).max() < MCL_TRACKING_TOL_M
    # The filter updates every 0.25 m; in between the estimate still moves with odometry,
    # so consecutive estimates differ on every moving step.
    moved = np.hypot(*np.diff(true[:, :2], axis=0).T) > 1e-6
    assert np.all(np.hypot(*np.diff(est[:, :2], axis=0).T)[moved] > 0.0)
    assert steps[-1].cov[0, 0] > 0.0


# Along y = 1.2 under box_world's shelf (x 2..4, y 1.7..2.3); an estimate 0.6 m south of
# the truth steers the true robot along y = 1.8, through the shelf.
UNDER_SHELF = [[1.0, 1.2], [5.5, 1.2]]
SOUTH_BIAS = np.array([0.0, -0.6, 0.0])


def shelf_clearance(true: np.ndarray) -> float:
    """Least distance from the true centres to the shelf's rectangle (m)."""
    dx = np.maximum(np.abs(true[:, 0] - 3.0) - 1.0, 0.0)
    dy = np.maximum(np.abs(true[:, 1] - 2.0) - 0.3, 0.0)
    return float(np.hypot(dx, dy).min())


def test_a_biased_estimate_drives_into_the_shelf_without_avoidance(box_sim):
    outcome, *_ = drive(
        box_sim, [1.0, 1.8, 0.0], UNDER_SHELF, localiser=Biased(box_sim, SOUTH_BIAS)
    )
    assert outcome == "collided"


def test_local_avoidance_keeps_clear_of_what_the_scan_sees(box_sim):
    # The estimate is wrong, the scan is not: the robot slides along the shelf and still
    # reaches the goal (by its estimate).
    localiser = Biased(box_sim, SOUTH_BIAS)
    actions: list[str] = []
    outcome, steps, true, _, _ = drive(
        box_sim,
        [1.0, 1.8, 0.0],
        UNDER_SHELF,
        localiser=localiser,
        avoid=AvoidanceConfig(),
        on_action=actions.append,
    )
    assert outcome == "reached"
    assert not any(s.collided for s in steps)
    assert shelf_clearance(true) >= RobotSpec().radius_m
    assert "avoid" in actions


def test_stop_method_stops_short_of_the_shelf_and_ends_stuck(box_sim):
    cfg = PursuitConfig(stuck_time_s=3.0)
    outcome, steps, true, _, _ = drive(
        box_sim,
        [1.0, 1.8, 0.0],
        UNDER_SHELF,
        cfg,
        localiser=Biased(box_sim, SOUTH_BIAS),
        avoid=AvoidanceConfig(method="stop"),
    )
    assert outcome == "stuck"
    assert not any(s.collided for s in steps)
    assert true[-1, 0] < 2.0 - RobotSpec().radius_m


def test_avoidance_leaves_an_open_path_to_pure_pursuit(box_sim):
    plain = drive(box_sim, [1.0, 4.0, 0.0], [[1.0, 4.0], [8.0, 4.0]])
    avoided = drive(box_sim, [1.0, 4.0, 0.0], [[1.0, 4.0], [8.0, 4.0]], avoid=AvoidanceConfig())
    assert plain[0] == avoided[0] == "reached"
    np.testing.assert_array_equal(plain[2], avoided[2])


def test_recoveries_run_in_order_then_the_drive_aborts(box_sim):
    # The goal is inside the east wall: avoidance stops the robot, every recovery fails.
    cfg = PursuitConfig(stuck_time_s=2.0)
    recovery = RecoveryConfig(max_retries=5, wait_s=0.5)
    actions: list[str] = []
    outcome, steps, _, _, _ = drive(
        box_sim,
        [8.0, 4.0, 0.0],
        [[8.0, 4.0], [9.9, 4.0]],
        cfg,
        avoid=AvoidanceConfig(),
        recoveries=Recoveries(recovery, RobotSpec().radius_m, DT_S),
        on_action=actions.append,
    )
    assert outcome == "aborted"
    assert not any(s.collided for s in steps)
    started = [a for a in actions if a in BEHAVIOURS]
    assert started == [*BEHAVIOURS, BEHAVIOURS[0]]


def test_without_retries_a_blocked_drive_ends_stuck(box_sim):
    cfg = PursuitConfig(stuck_time_s=2.0)
    outcome, *_ = drive(
        box_sim,
        [8.0, 4.0, 0.0],
        [[8.0, 4.0], [9.9, 4.0]],
        cfg,
        avoid=AvoidanceConfig(),
        recoveries=Recoveries(RecoveryConfig(max_retries=0), RobotSpec().radius_m, DT_S),
    )
    assert outcome == "stuck"


def test_a_run_may_continue_after_a_contact(box_sim):
    # Without avoidance the robot presses into the wall; each blocked step counts.
    cfg = PursuitConfig(stuck_time_s=2.0)
    outcome, steps, _, _, _ = drive(
        box_sim,
        [9.0, 4.0, 0.0],
        [[9.0, 4.0], [9.9, 4.0]],
        cfg,
        stop_on_collision=False,
        recoveries=Recoveries(RecoveryConfig(max_retries=2), RobotSpec().radius_m, DT_S),
    )
    assert outcome == "aborted"
    assert sum(s.collided for s in steps) > 1


def test_relocalise_restarts_the_localiser_at_a_pose(box_sim):
    mcl = box_mcl()
    loop = ClosedLoop(box_sim, DT_S, mcl)
    loop.reset([1.0, 4.0, 0.0], np.diag([0.01, 0.01, 0.0025]), seed=0)
    loop.relocalise(np.array([1.5, 4.0, 0.0]), np.diag([0.25, 0.25, 0.04]))
    step = loop.step(0.0, 0.0)
    np.testing.assert_allclose(step.estimate, [1.5, 4.0, 0.0])
    assert np.hypot(*(mcl.particles[:, :2] - [1.5, 4.0]).T).std() > 0.2
