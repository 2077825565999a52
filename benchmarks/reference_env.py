"""Today's gym env (before issue 18), kept here as the baseline of ``bench_env.py``.

:class:`TodayNavigationEnv` is :class:`~testbed.gym.env.NavigationEnv` as it was when
issue 18 was filed, on the simulator as it was then:

- **the env's step and info**: the action checked and clipped with numpy, the trail kept
  whether or not anything renders, the info built from array slices, the cost layer read
  through numpy, the observation's ranges divided into a float64 temporary;
- **the simulator**: ``reference_loop.TodaySimulator``, the simulator as it was then (see
  that module).

:class:`TodayEnvCode` is the first half alone (today's env code on this simulator), the
baseline the bench used before the simulator got its share.
Their numbers are the env's bit for bit (the library's speed-ups keep them); only the time
differs. They run on today's default lidar, PyBullet's. Not library code: benchmarks make
them by :data:`TODAY_ENV_ID` and :data:`TODAY_ENV_CODE_ID` to measure "today's env" in the
same run, with the wrappers ``gymnasium.make`` adds to the registered env.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from reference_loop import TodaySimulator

from testbed import MAX_EPISODE_STEPS
from testbed.gym.cost_layer import layer_costs
from testbed.gym.env import NavigationEnv
from testbed.gym.observation import OBS_EXTRA, UNCERTAINTY_SCALE_M
from testbed.localisation.protocol import particle_count
from worlds.errors import InputError
from worlds.se2 import wrap_scalar

TODAY_ENV_ID = "bench/TodayWarehouse-v0"
TODAY_ENV_CODE_ID = "bench/TodayEnvCodeWarehouse-v0"


def observation(ranges_m, max_range_m, pose_estimate, cov, goal_xy, distance_scale_m):
    """``testbed.gym.env.observation`` before issue 18 (the same numbers)."""
    n = len(ranges_m)
    out = np.empty(n + OBS_EXTRA, np.float32)
    out[:n] = np.fmin(ranges_m, max_range_m) / max_range_m
    x, y, yaw = pose_estimate.tolist()
    dx, dy = float(goal_xy[0]) - x, float(goal_xy[1]) - y
    c, s = math.cos(yaw), math.sin(yaw)
    bearing = math.atan2(-s * dx + c * dy, c * dx + s * dy)
    (a, b, _), (_, d, _), (_, _, var_yaw) = cov.tolist()
    worst_var = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)
    out[n:] = (
        min(math.hypot(dx, dy) / distance_scale_m, 1.0),
        math.cos(bearing),
        math.sin(bearing),
        min(math.sqrt(max(worst_var, 0.0)) / UNCERTAINTY_SCALE_M, 1.0),
        min(math.sqrt(max(var_yaw, 0.0)) / math.pi, 1.0),
    )
    return out


class TodayEnvCode(NavigationEnv):
    """The env's step, info and observation as they were before issue 18, on this
    simulator (see the module docstring)."""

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

    def _observe(self):
        state = self._state
        return observation(
            state.scan.ranges_m,
            self.config.lidar.max_range_m,
            state.estimate,
            state.cov,
            self._goal,
            self._diagonal_m,
        )

    def _info(self, collided, pose=None):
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


class TodayNavigationEnv(TodayEnvCode):
    """Today's env code on today's simulator (see the module docstring)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        cfg = self.config
        self._sim.close()
        self._sim = TodaySimulator(self.world, cfg.lidar, cfg.robot, cfg.odometry)


for env_id, entry_point in ((TODAY_ENV_ID, TodayNavigationEnv), (TODAY_ENV_CODE_ID, TodayEnvCode)):
    if env_id not in gym.registry:
        gym.register(
            id=env_id,
            entry_point=entry_point,
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs={"world": "warehouse", "lidar": {"backend": "pybullet"}},
        )
