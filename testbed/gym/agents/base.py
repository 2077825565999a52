"""The one interface every agent has, and the random agent.

An :class:`Agent` is told every reset (with the env, so a scripted agent can read the map
and the goal as a robot would know them) and asked for an action every step, from the
observation and the step's info. It acts through the env's action space only:
``(v / max_speed_mps, w / max_turn_radps)`` in ``[-1, 1]^2``.
"""

from __future__ import annotations

from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray


class Agent(Protocol):
    """What evaluation and the CLI need of an agent.

    Attributes:
        name: The agent's label in tables and figures.
        done: The agent has stopped by its own reckoning (a follower that believes it is
            at the goal, or has no path); evaluation then ends the episode.
    """

    name: str

    @property
    def done(self) -> bool: ...

    def reset(
        self, env: gym.Env, obs: NDArray[np.float32], info: dict[str, Any], seed: int
    ) -> None:
        """Start an episode of ``env`` (already reset to ``obs``, ``info``; ``seed`` its seed)."""

    def act(self, obs: NDArray[np.float32], info: dict[str, Any]) -> NDArray[np.float32]:
        """The action for this observation and the last step's info."""


class RandomAgent:
    """Uniform random actions, seeded by the episode's seed (a reproducible baseline)."""

    name = "random"
    done = False

    def __init__(self) -> None:
        self._rng = np.random.default_rng(0)

    def reset(
        self, env: gym.Env, obs: NDArray[np.float32], info: dict[str, Any], seed: int
    ) -> None:
        self._rng = np.random.default_rng(seed)

    def act(self, obs: NDArray[np.float32], info: dict[str, Any]) -> NDArray[np.float32]:
        return self._rng.uniform(-1.0, 1.0, 2).astype(np.float32)
