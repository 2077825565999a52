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
