"""Rollouts: an episode's totals add up its steps."""

import gymnasium as gym
import numpy as np
from helpers import box_world

import testbed  # noqa: F401  (registers the environment ids)
from testbed.gym.rollout import run_episode


def test_run_episode_totals_match_the_steps():
    env = gym.make("testbed/World-v0", world=box_world(), max_episode_steps=25)
    result = run_episode(env, lambda obs: np.array([0.3, 0.5], np.float32), seed=1)
    assert 1 <= result.steps <= 25
    assert result.truncated == (result.steps == 25 and not (result.success or result.collided))
    assert result.episode_cost == 0.0 and result.max_error_m == 0.0
    assert result.episode_return < 0.3 * 0.1 * 25  # progress can not exceed the distance driven
    env.close()
