"""Wrappers of the environment."""

import gymnasium as gym
import numpy as np
from helpers import box_world

import testbed  # noqa: F401  (registers the environment ids)
from testbed.gym.wrappers import CostTuple


def test_cost_tuple_wrapper_gives_safety_gymnasiums_six_tuple():
    env = CostTuple(
        gym.make(
            "testbed/World-v0",
            world=box_world(),
            cost="layer",
            cost_layer=lambda xy: np.full(len(xy), 0.5),
        )
    )
    env.reset(seed=0)
    *_, cost, _, _, info = env.step(env.action_space.sample())
    assert cost == info["cost"] == 0.5
    env.close()
