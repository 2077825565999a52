"""Pure pursuit: limits, rotation on the spot, monotone projection, stuck detection."""

import math

import numpy as np
import pytest

from testbed.control.pure_pursuit import Command, PurePursuit, PursuitConfig
from worlds import InputError

CFG = PursuitConfig()
# Rounding allowance on the speed and turn limits.
LIMIT_TOL = 1e-12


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
