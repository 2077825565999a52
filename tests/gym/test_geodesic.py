"""Distances along free space: a wall's detour measured, and the env's geodesic progress."""

import math

import numpy as np
import pytest

from testbed.gym.env import NavigationEnv
from testbed.gym.geodesic import geodesic_field


def test_the_field_goes_round_a_wall():
    free = np.ones((5, 7), bool)
    free[0:4, 3] = False  # a wall from the bottom, open in the top row
    field = geodesic_field(free, goal_cell=(0, 0), resolution_m=0.5)
    assert field[0, 0] == 0.0
    assert field[0, 2] == pytest.approx(1.0)  # two cells along the bottom row
    # Every path round the wall passes the gap at (ix=3, iy=4): three diagonal moves up
    # and one straight.
    through_gap = field[4, 3]
    assert through_gap == pytest.approx(0.5 * (1 + 3 * math.sqrt(2.0)))
    assert field[0, 4] > through_gap > math.hypot(3, 0) * 0.5
    assert np.isinf(field[~free]).all()
    closed = free.copy()
    closed[4, 3] = False
    assert np.isinf(geodesic_field(closed, (0, 0), 0.5)[0, 6])


def test_geodesic_progress_pays_the_distance_along_free_space():
    env = NavigationEnv(world="corridor", progress="geodesic", info="lean")
    env.reset(seed=3)
    start = env.unwrapped._potential
    total = 0.0
    cfg = env.config
    for _ in range(30):
        _, reward, terminated, _, info = env.step(np.array([0.5, 0.2], np.float32))
        total += reward + cfg.time_penalty + cfg.collision_penalty * info["collided"]
        total -= cfg.goal_reward * info["is_success"]
        if terminated:
            break
    # Potential-based: the progress over the steps telescopes to the potential's fall.
    assert total == pytest.approx(start - env.unwrapped._potential, abs=1e-9)
    assert start >= env.unwrapped._distance - 0.1  # never shorter than the straight line
    env.close()
