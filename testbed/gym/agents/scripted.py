"""Scripted agents: plan a path at the start of an episode, follow it by pure pursuit.

:class:`PathFollower` is the main job's robot driven through the env: at reset it plans
from the localiser's estimate to the goal on the env's map with OMPL
(:func:`planners.plan`; the shortest path, or the risk-aware one that trades length
against the integral of the task's alignability cost layer), then every step turns the
pure-pursuit command (:class:`~testbed.control.pure_pursuit.PurePursuit`, steering on the
*estimate* in ``info["pose_estimate"]``) into the env's normalised action
``(v / max_speed_mps, w / max_turn_radps)``. Planner, weight, clearance and follower
tuning are the env config's ``planner``, ``robot`` and ``control`` sections, as in
``testbed compare``. The follower is ``done`` when pure pursuit believes it has arrived or
is stuck, or when no path was found.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from testbed.control.pure_pursuit import PurePursuit
from worlds.errors import InputError

if TYPE_CHECKING:
    from planners import PlanResult

PathKind = Literal["shortest", "risk_aware"]
PATH_KINDS = ("shortest", "risk_aware")


class PathFollower:
    """Plan once per episode (shortest or risk-aware), then track the path by pure pursuit.

    Args:
        kind: ``shortest`` (risk weight 0) or ``risk_aware`` (the config's
            ``planner.weight``).
        cost: ``(H, W)`` risk layer in ``[0, 1]`` on the env's grid (the task's cost layer).

    Attributes:
        plan: The episode's plan; ``None`` before a reset or when no path was found.
    """

    def __init__(self, kind: PathKind, cost: NDArray[np.float64]) -> None:
        self.name = kind
        self.kind = kind
        self.cost = cost
        self.plan: PlanResult | None = None
        self._pursuit: PurePursuit | None = None
        self._scale = np.ones(2)
        self._dt_s = 0.0
        self._t_s = 0.0
        self._done = False

    @property
    def done(self) -> bool:
        return self._done

    def reset(
        self, env: gym.Env, obs: NDArray[np.float32], info: dict[str, Any], seed: int
    ) -> None:
        """Plan from the estimate to the goal on the env's map (``seed`` is not used: the
        plan is seeded by ``planner.seed``, as in the comparison)."""
        from planners import plan  # ompl: imported only when a follower plans

        nav = env.unwrapped
        cfg = nav.config
        spec = cfg.planner
        try:
            result = plan(
                nav.grid,
                info["pose_estimate"][:2],
                nav.goal_xy,
                self.cost,
                weight=0.0 if self.kind == "shortest" else spec.weight,
                planner=spec.name,
                time_limit_s=spec.time_limit_s,
                seed=spec.seed,
                robot_radius_m=cfg.robot.planning_radius_m,
            )
        except InputError:
            # The estimate or the goal is too close to an obstacle for the planning
            # clearance, or the goal is unreachable: no path, and the follower stops.
            result = None
        self._scale = np.array([cfg.max_speed_mps, cfg.max_turn_radps])
        self._dt_s, self._t_s = cfg.dt_s, 0.0
        self.plan = result if result is not None and result.solved else None
        self._pursuit = (
            None if self.plan is None else PurePursuit(self.plan.waypoints_xy, cfg.control)
        )
        self._done = self._pursuit is None

    def act(self, obs: NDArray[np.float32], info: dict[str, Any]) -> NDArray[np.float32]:
        if self._pursuit is None:
            return np.zeros(2, np.float32)
        command = self._pursuit.command(info["pose_estimate"], self._t_s)
        self._t_s += self._dt_s
        self._done = command.done or command.stuck
        action = np.array([command.v_mps, command.w_radps]) / self._scale
        return np.clip(action, -1.0, 1.0).astype(np.float32)
