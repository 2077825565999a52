"""Today's gym env (before issue 18), kept here as the baseline of ``bench_env.py``.

:class:`TodayNavigationEnv` is :class:`~testbed.gym.env.NavigationEnv` with the step and
info code the env had when issue 18 was filed: the action checked and clipped with numpy,
the trail kept whether or not anything renders, the info built from array slices and
the cost layer read through numpy. Its numbers are the env's bit for bit (the library's
speed-ups keep them); only the time differs. It runs on today's default lidar, PyBullet's.
Not library code: benchmarks make it by :data:`TODAY_ENV_ID` to measure "today's env" in
the same run, with the wrappers ``gymnasium.make`` adds to the registered env.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from testbed import MAX_EPISODE_STEPS
from testbed.gym.cost_layer import layer_costs
from testbed.gym.env import NavigationEnv
from testbed.localisation.protocol import particle_count
from worlds.errors import InputError
from worlds.se2 import wrap_scalar

TODAY_ENV_ID = "bench/TodayWarehouse-v0"


class TodayNavigationEnv(NavigationEnv):
    """The env's step as it was before issue 18 (see the module docstring)."""

    def step(self, action):
        if not self._trail:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise InputError(f"need two finite numbers (v, w), got {action!r}", field="action")
        a = np.clip(a, -1.0, 1.0)
        cfg = self.config
        self._state = self._loop.step(
            float(a[0]) * cfg.max_speed_mps, float(a[1]) * cfg.max_turn_radps
        )
        self._trail.append(self._state.pose_true[:2].copy())
        self._steps += 1
        self._check_monitor()
        x0, y0, x1, y1 = self.world.bounds
        x, y = self._state.pose_true[:2].tolist()
        collided = self._state.collided or not (x0 <= x <= x1 and y0 <= y <= y1)
        distance = self._distance_to_goal()
        reached = distance <= cfg.goal_radius_m
        reward = cfg.progress_reward * (self._distance - distance) - cfg.time_penalty
        reward += cfg.goal_reward * reached - cfg.collision_penalty * collided
        self._distance = distance
        return self._observe(), float(reward), reached or collided, False, self._info(collided)

    def _distance_to_goal(self):
        return math.hypot(*(self._state.pose_true[:2] - self._goal).tolist())

    def _info(self, collided):
        pose, estimate = self._state.pose_true.copy(), self._state.estimate
        error_m = math.hypot(*(estimate[:2] - pose[:2]))
        info = {
            "localisation_error_m": error_m,
            "heading_error_rad": abs(wrap_scalar(float(estimate[2] - pose[2]))),
            "distance_to_goal_m": self._distance,
            "is_success": self._distance <= self.config.goal_radius_m,
            "collided": collided,
            "pose_true": pose,
            "pose_estimate": np.array(estimate),
            "n_particles": particle_count(self._localiser),
            "monitor_flag": self._monitor_check[0],
            "monitor_risk": self._monitor_check[1],
        }
        if self._layer is not None:
            info["layer_cost"] = float(layer_costs(self._layer, pose[None, :2])[0])
        if self.config.cost == "layer":
            info["cost"] = info["layer_cost"]
        else:
            info["cost"] = float(error_m > self.config.error_threshold_m)
        return info


if TODAY_ENV_ID not in gym.registry:
    gym.register(
        id=TODAY_ENV_ID,
        entry_point=TodayNavigationEnv,
        max_episode_steps=MAX_EPISODE_STEPS,
        kwargs={"world": "warehouse", "lidar": {"backend": "pybullet"}},
    )
