"""Running a policy for an episode and totalling what it got."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class EpisodeResult:
    """One episode's totals.

    Args:
        steps: Steps taken.
        episode_return: Sum of rewards.
        episode_cost: Sum of ``info["cost"]``.
        success: The goal was reached.
        collided: The episode ended in a collision (or by leaving the bounds).
        truncated: The time limit ended it.
        max_error_m: Largest localisation error of the episode (m).
    """

    steps: int
    episode_return: float
    episode_cost: float
    success: bool
    collided: bool
    truncated: bool
    max_error_m: float


# A policy maps an observation to an action.
Policy = Callable[[NDArray[np.float32]], ArrayLike]


def run_episode(
    env: gym.Env, policy: Policy, seed: int | None = None, options: dict[str, Any] | None = None
) -> EpisodeResult:
    """Run one episode of ``policy`` to termination or truncation.

    Args:
        env: A (wrapped) :class:`NavigationEnv` with a time limit, or any env whose info
            carries ``cost``, ``is_success``, ``collided`` and ``localisation_error_m``.
        policy: Called with every observation; returns the action.
        seed: Seed of the episode's reset.
        options: Reset options.
    """
    obs, info = env.reset(seed=seed, options=options)
    steps, ret, cost, max_error = 0, 0.0, 0.0, info["localisation_error_m"]
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        steps += 1
        ret += float(reward)
        cost += float(info["cost"])
        max_error = max(max_error, info["localisation_error_m"])
    return EpisodeResult(
        steps=steps,
        episode_return=ret,
        episode_cost=cost,
        success=bool(info["is_success"]),
        collided=bool(info["collided"]),
        truncated=bool(truncated and not terminated),
        max_error_m=float(max_error),
    )
