"""Mitigation policies: when each acts on the monitor's flag, and what it does."""

import numpy as np
import pytest

from testbed.control.mitigation import Mitigation, MitigationConfig
from worlds.config import from_mapping
from worlds.errors import InputError

POSE = np.array([1.0, 2.0, 0.3])
COV = np.eye(3) * 0.01


def feed(m: Mitigation, flags, dt_s=0.5):
    return [m.observe(k * dt_s, f, POSE, COV) for k, f in enumerate(flags)]


def test_none_never_acts():
    m = Mitigation(MitigationConfig(), relocalise=lambda p, c: pytest.fail("acted"))
    assert set(feed(m, [True] * 20)) == {""}
    assert m.speed_scale == 1.0


def test_relocalise_after_persistent_flags_with_a_cooldown():
    calls = []
    cfg = MitigationConfig(policy="relocalise", persist_steps=3, relocalise_cooldown_s=5.0)
    m = Mitigation(cfg, relocalise=lambda p, c: calls.append((p, c)))
    actions = feed(m, [True, True, False, True, True, True, True, True] + [True] * 12)
    assert actions[:6] == ["", "", "", "", "", "relocalise"]
    assert actions.count("relocalise") == 2  # at 2.5 s and, after the 5 s cooldown, at 7.5 s
    pose, cov = calls[0]
    np.testing.assert_array_equal(pose, POSE)
    # The spread is along and across the estimate's heading (0.3 rad).
    along = np.array([np.cos(0.3), np.sin(0.3), 0.0])
    across = np.array([-np.sin(0.3), np.cos(0.3), 0.0])
    assert along @ cov @ along == pytest.approx(cfg.relocalise_std[0] ** 2)
    assert across @ cov @ across == pytest.approx(cfg.relocalise_std[1] ** 2)
    assert along @ cov @ across == pytest.approx(0.0, abs=1e-12)
    assert cov[2, 2] == pytest.approx(cfg.relocalise_std[2] ** 2)


def test_relocalise_only_where_the_map_is_alignable():
    cfg = MitigationConfig(policy="relocalise", persist_steps=1, relocalise_min_alpha=0.1)
    calls = []
    m = Mitigation(cfg, relocalise=lambda p, c: calls.append(p))
    aisle = [m.observe(0.5 * k, True, POSE, COV, alpha=0.01) for k in range(10)]
    assert set(aisle) == {""} and not calls
    assert m.observe(5.0, True, POSE, COV, alpha=0.3) == "relocalise"


def test_slow_down_while_flagged_and_for_the_hold_time():
    m = Mitigation(MitigationConfig(policy="slow_down", slow_factor=0.4, hold_s=1.0))
    scales = []
    for k, f in enumerate([False, True, False, False, False, False]):
        m.observe(0.5 * k, f, POSE, COV)
        scales.append(m.speed_scale)
    assert scales == [1.0, 0.4, 0.4, 0.4, 1.0, 1.0]


def test_replan_on_a_flag_when_a_plan_is_found():
    tries = []
    m = Mitigation(
        MitigationConfig(policy="replan_via_alignable", cooldown_s=1.0),
        replan=lambda est: tries.append(est) or len(tries) > 1,
    )
    assert feed(m, [True, True, True, True]) == ["", "replan", "", "replan"]


def test_mitigation_needs_the_monitor():
    from testbed.experiments.spec import ExperimentConfig

    with pytest.raises(InputError, match=r"monitor\.enabled"):
        from_mapping(ExperimentConfig, {"mitigation": {"policy": "slow_down"}})
    from_mapping(
        ExperimentConfig, {"monitor": {"enabled": True}, "mitigation": {"policy": "slow_down"}}
    )


def _drive(m: Mitigation, estimates, alpha=0.01, step_m=0.25):
    """Checks 0.5 s apart with the odometry advancing ``step_m`` along its own x each;
    ``alpha`` is one value or one per check."""
    alphas = np.broadcast_to(alpha, len(estimates))
    return [
        m.observe(0.5 * k, False, est, COV, alpha=a, odom_pose=np.array([step_m * k, 0, 0]))
        for k, (est, a) in enumerate(zip(estimates, alphas, strict=True))
    ]


def _along(k, yaw=0.3, start=(1.0, 2.0), step_m=0.25, offset=(0.0, 0.0)):
    u, n = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    xy = np.asarray(start) + (step_m * k + offset[0]) * u + offset[1] * n
    return np.array([*xy, yaw])


def test_dead_reckon_keeps_an_estimate_that_moves_with_the_odometry():
    m = Mitigation(
        MitigationConfig(policy="dead_reckon"), restart=lambda p, c: pytest.fail("acted")
    )
    # The odometry frame is not the world frame: its displacement turns with the estimate.
    assert set(_drive(m, [_along(k) for k in range(30)])) == {""}
    # Across the heading the filter is trusted (the walls fix it): no restart either.
    assert set(_drive(m, [_along(k, offset=(0.0, 0.1 * k)) for k in range(12)])) == {""}


def test_dead_reckon_restarts_a_lagging_estimate_at_the_odometry_reference():
    cfg = MitigationConfig(policy="dead_reckon", dead_reckon_tolerance_m=0.2)
    calls = []
    m = Mitigation(cfg, restart=lambda p, c: calls.append((p, c)))
    # The estimate falls 0.1 m behind per check: 0.1, 0.2 (within tolerance), then 0.3.
    estimates = [_along(k, offset=(-0.1 * k, 0.05)) for k in range(4)]
    assert _drive(m, estimates) == ["", "", "", "dead_reckon"]
    pose, cov = calls[0]
    # Restarted where the odometry says along the heading, across where the filter says.
    np.testing.assert_allclose(pose, _along(3, offset=(0.0, 0.05)), atol=1e-12)
    along = np.array([np.cos(0.3), np.sin(0.3), 0.0])
    assert along @ cov @ along == pytest.approx(cfg.dead_reckon_std[0] ** 2)
    assert cov[2, 2] == pytest.approx(cfg.dead_reckon_std[2] ** 2)


def test_dead_reckon_hands_back_to_the_filter_in_alignable_space():
    m = Mitigation(
        MitigationConfig(policy="dead_reckon"), restart=lambda p, c: pytest.fail("acted")
    )
    # The estimate falls 0.1 m behind the odometry per check throughout. Inside the aisle
    # (alpha 0.01) two checks build up 0.1 m of it; at the aisle's end (alpha 0.5) the
    # scan fixes the position, so the lag is the filter's call; the next aisle starts a
    # fresh reference, so the old lag never adds up to the 0.2 m tolerance.
    estimates = [_along(k, offset=(-0.1 * k, 0.0)) for k in range(8)]
    alpha = [0.01, 0.01, 0.5, 0.5, 0.5, 0.01, 0.01, 0.5]
    assert set(_drive(m, estimates, alpha)) == {""}
