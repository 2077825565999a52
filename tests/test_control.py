"""Pure pursuit: limits, rotation on the spot, monotone projection, closed-loop following."""

import math

import numpy as np
import pytest
from helpers import box_world, open_world

from testbed.control.pure_pursuit import Command, PurePursuit, PursuitConfig, follow
from testbed.sim.simulator import Simulator
from worlds import InputError

CFG = PursuitConfig()
# Rounding allowance on the speed and turn limits.
LIMIT_TOL = 1e-12
# The brief's bounds: lateral deviation on a straight line, cross-track on an L.
STRAIGHT_LATERAL_TOL_M = 0.05
L_CROSS_TRACK_TOL_M = 0.3
# Where a robot steered on a biased estimate settles: the bias, to this tolerance (m).
BIAS_TOL_M = 0.02

# In box_world: from the west end of the clear line y = 4 east, then north past the shelf.
L_PATH = np.array([[1.0, 4.0], [8.5, 4.0], [8.5, 7.0]])


def cross_track(path_xy: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Distance from each ``(M, 2)`` point to the polyline, computed independently."""
    a, d = path_xy[:-1], np.diff(path_xy, axis=0)
    t = np.clip(np.einsum("mkj,kj->mk", xy[:, None, :] - a[None], d) / (d * d).sum(1), 0.0, 1.0)
    closest = a[None] + t[..., None] * d[None]
    return np.linalg.norm(closest - xy[:, None, :], axis=2).min(axis=1)


@pytest.fixture
def open_sim():
    with Simulator(open_world()) as s:
        yield s


@pytest.fixture
def box_sim():
    with Simulator(box_world()) as s:
        yield s


# ------------------------------------------------------------------ the controller


def test_commands_respect_limits_for_random_poses():
    rng = np.random.default_rng(0)
    for _ in range(20):
        path = np.cumsum(rng.uniform(-2.0, 2.0, (6, 2)), axis=0)
        pursuit = PurePursuit(path, CFG)
        for i in range(50):
            pose = np.array([*(path[0] + rng.uniform(-3.0, 3.0, 2)), rng.uniform(-4.0, 4.0)])
            cmd = pursuit.command(pose, 0.1 * i)
            assert 0.0 <= cmd.v_mps <= CFG.max_speed_mps + LIMIT_TOL
            assert abs(cmd.w_radps) <= CFG.max_turn_radps + LIMIT_TOL
            assert 0.0 <= cmd.progress_m <= pursuit.length_m + LIMIT_TOL


def test_turn_limit_keeps_the_curvature():
    # The pursued point 0.8 m ahead and 0.5 m left: kappa = 2 sin(alpha) / d = 1.12 / m
    # would need w = 0.56 rad/s at 0.5 m/s, so v drops and w saturates, on the same circle.
    cfg = PursuitConfig(max_turn_radps=0.4)
    pursuit = PurePursuit([[0.0, 0.0], [10.0, 0.0]], cfg)
    cmd = pursuit.command([0.0, -0.5, 0.0], 0.0)
    dx, dy = cmd.lookahead_xy - np.array([0.0, -0.5])
    kappa = 2.0 * math.sin(math.atan2(dy, dx)) / math.hypot(dx, dy)
    assert kappa * cfg.max_speed_mps > cfg.max_turn_radps
    assert cmd.w_radps == pytest.approx(cfg.max_turn_radps)
    assert cmd.v_mps < cfg.max_speed_mps
    assert cmd.w_radps / cmd.v_mps == pytest.approx(kappa)


def test_straight_ahead_drives_at_cruise_speed_and_slows_near_the_goal():
    pursuit = PurePursuit([[0.0, 0.0], [10.0, 0.0]], CFG)
    cmd = pursuit.command([1.0, 0.0, 0.0], 0.0)
    assert cmd.v_mps == pytest.approx(CFG.max_speed_mps)
    assert cmd.w_radps == pytest.approx(0.0)
    np.testing.assert_allclose(cmd.lookahead_xy, [1.0 + CFG.lookahead_m, 0.0])
    near = pursuit.command([9.5, 0.0, 0.0], 0.1)
    assert near.v_mps == pytest.approx(CFG.max_speed_mps * 0.5 / CFG.slowdown_m)
    np.testing.assert_allclose(near.lookahead_xy, [10.0, 0.0])  # clamped to the end
    done = pursuit.command([9.9, 0.05, 0.0], 0.2)
    assert done.done and done.v_mps == 0.0 and done.w_radps == 0.0


@pytest.mark.parametrize("yaw", [math.pi, 2.0, -2.0, -math.pi / 2.0])
def test_large_heading_error_rotates_in_place(yaw):
    pursuit = PurePursuit([[0.0, 0.0], [5.0, 0.0]], CFG)
    cmd = pursuit.command([0.0, 0.0, yaw], 0.0)
    assert cmd.v_mps == 0.0
    assert abs(cmd.w_radps) == pytest.approx(CFG.max_turn_radps)
    # It turns the short way round (towards yaw 0).
    assert math.copysign(1.0, cmd.w_radps) == -math.copysign(1.0, math.sin(yaw) or 1.0)


def test_projection_never_moves_back():
    pursuit = PurePursuit([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]], CFG)
    assert pursuit.command([3.0, 0.1, 0.0], 0.0).progress_m == pytest.approx(3.0)
    # The robot drifts back along the path: progress holds.
    assert pursuit.command([1.0, 0.0, 0.0], 0.1).progress_m == pytest.approx(3.0)
    assert pursuit.command([2.5, -0.2, 0.0], 0.2).progress_m == pytest.approx(3.0)
    assert pursuit.command([4.1, 1.0, 1.6], 0.3).progress_m == pytest.approx(5.0)
    # Back near the first segment, it stays on the second.
    cmd = pursuit.command([3.0, 0.0, 0.0], 0.4)
    assert cmd.progress_m == pytest.approx(5.0)
    assert cmd.cross_track_m == pytest.approx(math.hypot(1.0, 1.0))
    pursuit.reset()
    assert pursuit.command([1.0, 0.0, 0.0], 0.0).progress_m == pytest.approx(1.0)


def test_projection_does_not_short_cut_a_hairpin():
    # The return leg is 0.5 m from the outbound one; a robot near the start is closer to
    # the return leg but must not skip 10 m of path.
    pursuit = PurePursuit([[0.0, 0.0], [5.0, 0.0], [5.0, 0.5], [0.0, 0.5]], CFG)
    cmd = pursuit.command([0.5, 0.3, 0.0], 0.0)
    assert cmd.progress_m == pytest.approx(0.5)
    assert cmd.cross_track_m == pytest.approx(0.3)
    assert not cmd.done


def test_closed_loop_path_is_not_done_at_the_start():
    square = [[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0], [0.0, 0.0]]
    cmd = PurePursuit(square, CFG).command([0.0, 0.0, 0.0], 0.0)
    assert not cmd.done and cmd.v_mps > 0.0


def test_stuck_after_stuck_time_without_progress():
    pursuit = PurePursuit([[0.0, 0.0], [5.0, 0.0]], CFG)
    dt = 0.1
    stuck_at = None
    for k in range(200):
        cmd = pursuit.command([0.5, 0.0, 0.0], k * dt)  # the robot never moves
        if cmd.stuck:
            stuck_at = k * dt
            break
    assert stuck_at == pytest.approx(CFG.stuck_time_s)
    assert cmd.v_mps == 0.0 and cmd.w_radps == 0.0
    pursuit.reset()
    assert not pursuit.command([0.5, 0.0, 0.0], 0.0).stuck


def test_progress_restarts_the_stuck_timer():
    cfg = PursuitConfig(stuck_time_s=1.0, stuck_distance_m=0.1)
    pursuit = PurePursuit([[0.0, 0.0], [50.0, 0.0]], cfg)
    # 0.15 m per second: slow, but enough progress, never stuck.
    assert not any(pursuit.command([0.015 * k, 0.0, 0.0], 0.1 * k).stuck for k in range(300))


def test_time_must_not_go_back():
    pursuit = PurePursuit([[0.0, 0.0], [5.0, 0.0]], CFG)
    pursuit.command([0.0, 0.0, 0.0], 1.0)
    with pytest.raises(InputError) as err:
        pursuit.command([0.0, 0.0, 0.0], 0.5)
    assert err.value.field == "t_s"


def test_command_is_a_frozen_record():
    cmd = PurePursuit([[0.0, 0.0], [5.0, 0.0]]).command([0.0, 0.0, 0.0], 0.0)
    assert isinstance(cmd, Command)
    with pytest.raises(AttributeError):
        cmd.v_mps = 1.0  # type: ignore[misc]


# -------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("lookahead_m", 0.0),
        ("max_speed_mps", -0.5),
        ("max_turn_radps", math.nan),
        ("min_speed_mps", 0.0),
        ("min_speed_mps", 0.6),  # above max_speed_mps
        ("slowdown_m", math.inf),
        ("goal_tolerance_m", -0.1),
        ("rotate_in_place_rad", 0.0),
        ("rotate_in_place_rad", 3.5),  # above pi
        ("stuck_distance_m", 0.0),
        ("stuck_time_s", -1.0),
        ("projection_window_m", 0.0),
        ("max_time_s", 0.0),
        ("lookahead_m", True),
        ("lookahead_m", "0.8"),
    ],
)
def test_config_validation(name, value):
    with pytest.raises(InputError) as err:
        PursuitConfig(**{name: value})
    assert err.value.field == f"control.{name}"


@pytest.mark.parametrize(
    "path",
    [
        [[1.0, 2.0]],
        [[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]],
        np.zeros((0, 2)),
        [[0.0, 0.0], [1.0, math.nan]],
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
        [0.0, 1.0],
        [["a", "b"], ["c", "d"]],
    ],
)
def test_degenerate_paths_are_rejected(path):
    with pytest.raises(InputError) as err:
        PurePursuit(path)
    assert err.value.field == "path_xy"


def test_consecutive_duplicates_are_dropped():
    pursuit = PurePursuit([[0.0, 0.0], [0.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 1.0]])
    np.testing.assert_array_equal(pursuit.path_xy, [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]])
    assert pursuit.length_m == pytest.approx(3.0)


def test_bad_estimate_is_rejected():
    with pytest.raises(InputError) as err:
        PurePursuit([[0.0, 0.0], [1.0, 0.0]]).command([0.0, 0.0], 0.0)
    assert err.value.field == "estimate_pose"


# -------------------------------------------------------------------- closed loop


def test_straight_path_from_ground_truth(open_sim):
    goal = np.array([10.0, 5.0])
    open_sim.reset([1.0, 5.0, 0.05])  # a small heading error to correct
    result = follow(open_sim, [[1.0, 5.0], goal], CFG)
    assert result.outcome == "reached"
    assert np.linalg.norm(result.final_pose_true[:2] - goal) <= CFG.goal_tolerance_m
    assert np.abs(result.poses_true[:, 1] - 5.0).max() < STRAIGHT_LATERAL_TOL_M
    assert np.all(np.diff(result.progress_m) >= 0.0)
    n = len(result.t_s)
    assert result.poses_true.shape == result.poses_est.shape == (n, 3)
    assert result.commands.shape == (n, 2)
    np.testing.assert_array_equal(result.poses_true, result.poses_est)  # steered on truth
    # About 9 m at 0.5 m/s, with the slow-down at the end.
    assert 18.0 < result.t_s[-1] < 21.0


def test_l_shaped_path_in_box_world(box_sim):
    box_sim.reset([1.0, 4.0, 0.0])
    result = follow(box_sim, L_PATH, CFG)
    assert result.outcome == "reached"
    assert result.collisions == 0
    assert cross_track(L_PATH, result.poses_true[:, :2]).max() < L_CROSS_TRACK_TOL_M


def test_starts_by_turning_round_then_follows(open_sim):
    open_sim.reset([1.0, 5.0, math.pi])
    result = follow(open_sim, [[1.0, 5.0], [6.0, 5.0]], CFG)
    assert result.outcome == "reached"
    assert result.commands[0, 0] == 0.0 and abs(result.commands[0, 1]) > 0.0


def test_biased_estimate_offsets_the_true_trajectory(open_sim):
    # The estimate is 0.3 m east of the truth; the follower puts the estimate on the
    # path x = 5, so the true robot runs 0.3 m west of it.
    bias = np.array([0.3, 0.0, 0.0])
    open_sim.reset([5.0, 1.0, math.pi / 2.0])
    result = follow(
        open_sim, [[5.0, 1.0], [5.0, 8.0]], CFG, estimator=lambda sim, _step: sim.pose + bias
    )
    assert result.outcome == "reached"
    np.testing.assert_allclose(
        result.poses_est - result.poses_true, np.tile(bias, (len(result.t_s), 1))
    )
    settled = result.poses_true[result.poses_true[:, 1] > 4.0]
    np.testing.assert_allclose(settled[:, 0], 5.0 - bias[0], atol=BIAS_TOL_M)
    assert abs(result.final_pose_true[0] - (5.0 - bias[0])) < BIAS_TOL_M


def test_estimator_sees_each_step(open_sim):
    seen = []

    def estimator(sim, step):
        seen.append(step)
        return sim.pose

    open_sim.reset([1.0, 5.0, 0.0])
    result = follow(open_sim, [[1.0, 5.0], [3.0, 5.0]], CFG, estimator=estimator)
    assert seen[0] is None
    assert len(seen) == len(result.t_s)
    np.testing.assert_array_equal(seen[-1].pose_true, result.final_pose_true)


def test_path_into_a_wall_collides(box_sim):
    # The east wall's inner face is at x = 9.8; the robot (radius 0.25) stops at 9.55.
    box_sim.reset([8.0, 4.0, 0.0])
    result = follow(box_sim, [[8.0, 4.0], [9.9, 4.0]], CFG)
    assert result.outcome == "collided"
    assert result.collisions == 1
    assert not result.reached and not result.stuck
    assert 9.5 < result.final_pose_true[0] < 9.55


def test_blocked_robot_ends_stuck(box_sim):
    cfg = PursuitConfig(stuck_time_s=3.0)
    box_sim.reset([9.54, 4.0, 0.0])  # 0.01 m from the wall, the path goes through it
    result = follow(box_sim, [[9.54, 4.0], [11.0, 4.0]], cfg, stop_on_collision=False)
    assert result.stuck and not result.reached and not result.timed_out
    assert result.collisions == len(result.t_s) - 1  # every step but the last was blocked
    assert result.t_s[-1] == pytest.approx(cfg.stuck_time_s)


def test_time_limit(open_sim):
    cfg = PursuitConfig(max_time_s=2.0)
    open_sim.reset([1.0, 5.0, 0.0])
    result = follow(open_sim, [[1.0, 5.0], [20.0, 5.0]], cfg, dt_s=0.1)
    assert result.outcome == "timed_out"
    assert len(result.t_s) == 20
    assert result.final_pose_true[0] == pytest.approx(1.0 + 2.0 * CFG.max_speed_mps)


def test_bad_dt_is_rejected(open_sim):
    open_sim.reset([1.0, 5.0, 0.0])
    with pytest.raises(InputError) as err:
        follow(open_sim, [[1.0, 5.0], [3.0, 5.0]], dt_s=0.0)
    assert err.value.field == "dt_s"
