"""Recovery behaviours: nav2's round robin, bounded retries, the reset after progress."""

import math

import numpy as np
import pytest

from testbed.control.recoveries import BEHAVIOURS, Recoveries, RecoveryConfig
from worlds.errors import InputError
from worlds.lidar import Scan

DT_S = 0.1


def test_round_robin_and_bounded_retries():
    rec = Recoveries(RecoveryConfig(max_retries=3), 0.25, DT_S)
    assert [rec.start() for _ in range(3)] == list(BEHAVIOURS[:3])
    assert rec.exhausted
    rec.finished(progress_m=1.0)
    rec.progress(2.9)  # less than reset_after_m (2 m) since the last recovery
    assert rec.exhausted
    rec.progress(3.0)
    assert not rec.exhausted
    assert rec.start() == BEHAVIOURS[3]  # the round robin goes on where it was


def test_behaviour_commands_start_with_a_stop_and_do_what_they_say():
    cfg = RecoveryConfig()
    rec = Recoveries(cfg, 0.25, DT_S)
    spin = rec.commands("spin")
    assert spin[0] == (0.0, 0.0)
    assert sum(w for _, w in spin) * DT_S == pytest.approx(
        cfg.spin_rad, abs=cfg.spin_speed_radps * DT_S
    )
    back = rec.commands("back_up")
    assert -sum(v for v, _ in back) * DT_S == pytest.approx(cfg.back_up_m, abs=1e-9)
    assert len(rec.commands("wait")) * DT_S == pytest.approx(cfg.wait_s)
    assert rec.commands("clear_replan") == [(0.0, 0.0)]


def test_back_up_is_blocked_by_an_obstacle_behind():
    rec = Recoveries(RecoveryConfig(), 0.25, DT_S)
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    behind = Scan(np.where(np.cos(angles) < -0.99, 0.3, np.inf), angles)
    assert rec.blocked(-0.1, behind, 3.0, 0.05)
    assert not rec.blocked(0.0, behind, 3.0, 0.05)
    assert not rec.blocked(-0.1, Scan(np.full(360, np.inf), angles), 3.0, 0.05)


def test_unknown_behaviour_is_an_error_naming_the_field():
    from worlds.config import from_mapping

    with pytest.raises(InputError, match="behaviours"):
        from_mapping(RecoveryConfig, {"behaviours": ["dance"]})
