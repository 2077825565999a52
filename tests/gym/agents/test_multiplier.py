"""The multipliers' update laws against sequences worked out by hand, and the budget's
curriculum."""

import pytest

from testbed.gym.agents.multiplier import AnnealedBudget, DualAscent, PIDLagrangian


def test_dual_ascent_steps_on_the_excess_and_stops_at_zero():
    law = DualAscent(lr=0.5)
    # 0 + 0.5 * (3 - 1) = 1; 1 + 0.5 * (0 - 1) = 0.5; 0.5 - 0.5 = 0; max(0, 0 - 0.25) = 0.
    assert [law.update(c, 1.0) for c in (3.0, 0.0, 0.0, 0.5)] == [1.0, 0.5, 0.0, 0.0]


def test_pid_lagrangian_follows_the_hand_computed_sequence():
    law = PIDLagrangian(kp=1.0, ki=0.5, kd=2.0, d_delay=2, p_ema=0.5, d_ema=0.5)
    # cost 3, budget 1: delta 2; I = 0.5 * 2 = 1; P = 0.5 * 2 = 1; D = 0.5 * 3 = 1.5
    #   against D two updates back (0): rise 1.5; lam = 1 + 1 + 2 * 1.5 = 5.
    # cost 2: delta 1; I = 1.5; P = 0.5 + 0.5 = 1; D = 0.75 + 1 = 1.75, rise 1.75 - 0;
    #   lam = 1 + 1.5 + 3.5 = 6.
    # cost 0: delta -1; I = 1; P = 0.5 - 0.5 = 0; D = 0.875, below 1.5 two back: rise 0;
    #   lam = 1.
    # cost 4: delta 3; I = 2.5; P = 1.5; D = 0.4375 + 2 = 2.4375, rise over 1.75 = 0.6875;
    #   lam = 1.5 + 2.5 + 1.375 = 5.375.
    got = [law.update(c, 1.0) for c in (3.0, 2.0, 0.0, 4.0)]
    assert got == pytest.approx([5.0, 6.0, 1.0, 5.375], rel=1e-12)
    assert law.multiplier == got[-1]


def test_pid_lagrangian_is_capped_and_its_integral_does_not_wind_below_zero():
    capped = PIDLagrangian(kp=1.0, ki=0.5, kd=2.0, d_delay=2, p_ema=0.5, d_ema=0.5, maximum=5.2)
    assert [capped.update(c, 1.0) for c in (3.0, 2.0, 0.0, 4.0)] == pytest.approx(
        [5.0, 5.2, 1.0, 5.2], rel=1e-12
    )
    law = PIDLagrangian(kp=0.0, ki=1.0, kd=0.0, p_ema=0.0, d_ema=0.0)
    # A long stretch under budget leaves the integral at 0, so the first excess acts at once.
    assert [law.update(c, 1.0) for c in (0.0, 0.0, 0.0, 1.5)] == [0.0, 0.0, 0.0, 0.5]


def test_annealed_budget_falls_from_the_first_cost():
    budget = AnnealedBudget(0.06, steps=100)
    assert budget.at(0, 0.1) == pytest.approx(0.1)
    assert budget.at(50, 0.5) == pytest.approx(0.08)  # the start stays the first cost
    assert budget.at(100, 0.5) == pytest.approx(0.06)
    assert budget.at(400, 0.5) == pytest.approx(0.06)
    assert AnnealedBudget(0.06, steps=100).at(10, 0.01) == 0.06  # already within budget
    assert AnnealedBudget(0.06).at(0, 0.3) == 0.06  # no curriculum
