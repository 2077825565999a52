"""Wrappers of the navigation environment, one per concern."""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym


class CostTuple(gym.Wrapper):
    """Safety-Gymnasium's step API: ``(obs, reward, cost, terminated, truncated, info)``.

    The cost is ``info["cost"]``, which stays in ``info`` too.
    """

    def step(self, action: Any) -> tuple[Any, SupportsFloat, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, float(info["cost"]), terminated, truncated, info
