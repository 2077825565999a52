"""Local obstacle avoidance: pure pursuit checked against the live scan, a sampler when blocked.

:class:`LocalController` wraps the global :class:`~testbed.control.pure_pursuit.PurePursuit`
follower (which steers on the pose *estimate*) with a collision check on a
:class:`~testbed.control.local_costmap.LocalCostmap` built from the current scan (which
does not depend on the estimate). Each step:

1. pure pursuit proposes ``(v, w)`` towards its lookahead point;
2. that command is rolled out as a constant arc over ``horizon_s`` and checked against
   the costmap, as nav2's Regulated Pure Pursuit does with ``use_collision_detection``;
   when every point of the arc keeps ``radius + safety_margin_m`` clear, and the arc
   stays ``inflation_m`` beyond that, the command goes out unchanged (so in open space the
   robot drives exactly as the follower alone);
3. otherwise a DWB-style sampler scores a ``speeds x turn_rates`` lattice of constant
   arcs, the pursuit command among them, in one vectorised pass over candidates, time
   steps and costmap cells: arcs that come closer than ``radius + safety_margin_m`` are
   rejected; the others pay the distance from the arc's end to the lookahead point (path
   following, in the robot frame through the estimate), an obstacle cost that grows
   linearly inside ``inflation_m`` and a speed cost; the cheapest goes out.

Why this design: Regulated Pure Pursuit alone stops in front of an obstacle the estimate
does not explain (the robot in an aisle with a lateral error) and never steers around it;
a sampler alone changes the tracking everywhere. The hybrid keeps pure pursuit where the
lidar sees room and deviates only where it must. A pure-stop mode (``method: stop``, RPP's
behaviour: slow down, then stop before the collision) is kept for comparison.

Frames: commands in the robot frame (v forward m/s, w counter-clockwise rad/s); the
costmap and the rollouts in the robot frame at the scan's pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from testbed.control.local_costmap import LocalCostmap, ScanMemory
from testbed.control.pure_pursuit import Command, PurePursuit
from worlds.config import Count, Flag, NonNegativeFloat, NonNegativeInt, PositiveFloat, stage
from worlds.lidar import LidarSpec, Scan

# Below this turn rate an arc is a straight line (rad/s).
STRAIGHT_W_RADPS = 1e-9


@stage("avoidance")
class AvoidanceConfig:
    """Local obstacle avoidance from the live scan.

    Args:
        enabled: Check every command against the current scan (off: pure pursuit alone,
            the loop of earlier versions).
        method: ``sampler`` (steer around what blocks the pursuit arc) or ``stop``
            (Regulated Pure Pursuit's collision check: slow down, then stop).
        window_m: Half side of the rolling local costmap (m).
        resolution_m: Its cell side (m).
        safety_margin_m: Clearance beyond the robot radius an arc must keep (m).
        inflation_m: Beyond ``radius + safety_margin_m``, the band over which the
            obstacle cost falls to zero and the pursuit command is trusted unchanged (m).
        horizon_s: Length of the rolled-out arcs (s).
        speeds: Forward speeds of the sampler lattice, ``0 .. max_speed_mps``.
        turn_rates: Turn rates of the lattice, ``-max_turn .. max_turn`` (odd keeps 0).
        path_weight: Cost per metre between an arc's end and the lookahead point.
        obstacle_weight: Cost of an arc that touches the inflation band's inner edge.
        speed_weight: Cost of standing still (linear in the missing speed).
        memory_scans: Earlier scans the costmap remembers besides the current one,
            moved by odometry and cleared by the current beams
            (:class:`~testbed.control.local_costmap.ScanMemory`); 0: the current scan only.
        clear_margin_m: A beam clears a remembered point it reaches this far beyond (m).
    """

    enabled: Flag = True
    method: Literal["sampler", "stop"] = "sampler"
    window_m: PositiveFloat = 3.0
    resolution_m: PositiveFloat = 0.05
    safety_margin_m: NonNegativeFloat = 0.05
    inflation_m: PositiveFloat = 0.3
    horizon_s: PositiveFloat = 1.5
    speeds: Count = 6
    turn_rates: Count = 21
    path_weight: NonNegativeFloat = 1.0
    obstacle_weight: NonNegativeFloat = 1.0
    speed_weight: NonNegativeFloat = 0.3
    memory_scans: NonNegativeInt = 0
    clear_margin_m: PositiveFloat = 0.1


@dataclass(frozen=True)
class LocalCommand:
    """What the local controller sends and why.

    Args:
        command: The global follower's command with ``v_mps``/``w_radps`` replaced by the
            ones sent.
        avoided: The pursuit command was changed (blocked or too close to an obstacle).
        clearance_m: Smallest clearance along the command's arc (m); ``inf`` with no
            obstacle in the window.
    """

    command: Command
    avoided: bool
    clearance_m: float


def rollouts(
    v_mps: NDArray[np.float64], w_radps: NDArray[np.float64], dt_s: float, steps: int
) -> NDArray[np.float64]:
    """Robot-frame positions along constant-velocity arcs from the origin.

    Args:
        v_mps, w_radps: ``(K,)`` forward speeds (m/s) and turn rates (rad/s).
        dt_s: Time between samples (s).
        steps: Samples per arc, at ``dt_s .. steps * dt_s``.

    Returns:
        ``(K, steps, 2)`` positions (m).
    """
    t = dt_s * np.arange(1, steps + 1)
    v, w = v_mps[:, None], w_radps[:, None]
    straight = np.abs(w) < STRAIGHT_W_RADPS
    safe_w = np.where(straight, 1.0, w)
    wt = w * t
    x = np.where(straight, v * t, v / safe_w * np.sin(wt))
    y = np.where(straight, 0.0, v / safe_w * (1.0 - np.cos(wt)))
    return np.stack([x, y], axis=-1)


class LocalController:
    """The global follower plus collision checking and avoidance on the live scan.

    Args:
        follower: The global path follower (steers on the estimate).
        config: Avoidance settings.
        radius_m: The robot's disc radius (m).
        dt_s: Control period (s): the rollouts' sample spacing.
        lidar: The lidar, for where it sits on the robot (``lidar.mount``); ``None``: at
            the robot's centre, facing forward.
    """

    def __init__(
        self,
        follower: PurePursuit,
        config: AvoidanceConfig,
        radius_m: float,
        dt_s: float,
        lidar: LidarSpec | None = None,
    ) -> None:
        self.follower = follower
        self.lidar = lidar
        self.config = config
        self.radius_m = radius_m
        self.dt_s = dt_s
        self._steps = max(1, math.ceil(config.horizon_s / dt_s - 1e-9))
        pursuit = follower.config
        v = np.linspace(0.0, pursuit.max_speed_mps, config.speeds + 1)[1:]
        w = np.linspace(-pursuit.max_turn_radps, pursuit.max_turn_radps, config.turn_rates)
        vv, ww = np.meshgrid(np.r_[0.0, v], w)
        self._lattice = np.column_stack([vv.ravel(), ww.ravel()])
        self.memory = (
            ScanMemory(config.memory_scans, config.clear_margin_m, lidar)
            if config.memory_scans
            else None
        )

    def clear(self) -> None:
        """Clear the costmap's memory (the ``clear_replan`` recovery)."""
        if self.memory is not None:
            self.memory.clear()

    def command(
        self,
        estimate: NDArray[np.float64],
        t_s: float,
        scan: Scan,
        odom_pose: NDArray[np.float64] | None = None,
    ) -> LocalCommand:
        """The command for this step.

        Args:
            estimate: ``(3,)`` the pose estimate (world frame): the follower's input.
            t_s: Time (s), non-decreasing.
            scan: The current scan, taken at the true pose (the lidar's frame).
            odom_pose: ``(3,)`` the odometry pose of the scan (moves the costmap's memory;
                needed with ``memory_scans``).
        """
        cmd = self.follower.command(estimate, t_s)
        cfg = self.config
        remembered = None
        if self.memory is not None:
            if odom_pose is None:
                raise ValueError("a costmap with memory_scans needs the odometry pose")
            remembered = self.memory.update(scan, odom_pose)
        if cmd.done or cmd.stuck:
            return LocalCommand(cmd, False, math.inf)
        costmap = LocalCostmap(scan, cfg.window_m, cfg.resolution_m, remembered, self.lidar)
        if costmap.n_obstacles == 0:
            return LocalCommand(cmd, False, math.inf)
        lethal = self.radius_m + cfg.safety_margin_m
        # Turning on the spot sweeps nothing but the disc the robot is in: the robot's
        # position first, then the pursuit arc, in one query.
        pursuit = rollouts(np.array([cmd.v_mps]), np.array([cmd.w_radps]), self.dt_s, self._steps)
        near = costmap.clearance(np.vstack([np.zeros((1, 2)), pursuit[0]]))
        here, pursuit_clear = float(near[0]), float(near.min())
        if pursuit_clear >= lethal + cfg.inflation_m:
            return LocalCommand(cmd, False, pursuit_clear)
        candidates = np.vstack([[cmd.v_mps, cmd.w_radps], self._lattice])
        paths = rollouts(candidates[:, 0], candidates[:, 1], self.dt_s, self._steps)
        clear = np.minimum(costmap.clearance(paths).min(axis=1), here)
        if cfg.method == "stop":
            return self._regulated(cmd, clear[0], lethal)
        carrot = _to_robot_frame(estimate, cmd.lookahead_xy)
        end = paths[:, -1, :]
        cost = (
            cfg.path_weight * np.hypot(*(end - carrot).T)
            + cfg.obstacle_weight
            * np.clip((lethal + cfg.inflation_m - clear) / cfg.inflation_m, 0, 1)
            + cfg.speed_weight * (1.0 - candidates[:, 0] / self.follower.config.max_speed_mps)
        )
        cost[clear < lethal] = math.inf
        k = int(np.argmin(cost))
        if not math.isfinite(cost[k]):
            return LocalCommand(replace(cmd, v_mps=0.0, w_radps=0.0), True, float(clear[0]))
        v, w = candidates[k]
        return LocalCommand(replace(cmd, v_mps=float(v), w_radps=float(w)), k != 0, float(clear[k]))

    def _regulated(self, cmd: Command, clear: float, lethal: float) -> LocalCommand:
        """RPP's behaviour: scale the speed down in the inflation band, stop before contact."""
        if clear < lethal:
            return LocalCommand(replace(cmd, v_mps=0.0, w_radps=0.0), True, clear)
        scale = (clear - lethal) / self.config.inflation_m
        v = max(self.follower.config.min_speed_mps, cmd.v_mps * scale)
        w = cmd.w_radps * (v / cmd.v_mps) if cmd.v_mps > 0 else cmd.w_radps
        return LocalCommand(replace(cmd, v_mps=v, w_radps=w), True, clear)


def _to_robot_frame(pose: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    dx, dy = xy[0] - pose[0], xy[1] - pose[1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy])
