"""Recovery behaviours, sequenced as nav2's default behaviour tree does.

When the follower makes no progress (its stuck timer runs out), nav2 stops the robot and
runs one recovery of a round robin, then tries to follow the path again; after
``number_of_retries`` failed tries the navigation is aborted. :class:`Recoveries` is that
round robin over ``behaviours`` (nav2's default order: clear the costmaps and replan,
spin, wait, back up), each one a short sequence of velocity commands:

- ``clear_replan``: one stopped step; the local costmap forgets the scans it remembers
  (``avoidance.memory_scans``; without a memory it holds the current scan only), and the
  path is re-planned from the current estimate (the caller's ``replan``, by default the
  remaining path rejoined from the estimate);
- ``spin``: turn on the spot by ``spin_rad`` (a disc sweeps nothing new; the lidar sees
  new structure, which is what lets a lost filter relocalise);
- ``wait``: stand still ``wait_s``;
- ``back_up``: reverse ``back_up_m`` at ``back_up_speed_mps``, stopping early if the
  reversed arc would come within the robot radius of what the scan sees.

Each behaviour starts with a stopped step. The retry count is reset once the follower has
made ``reset_after_m`` of progress since the last recovery, so a long multi-lap run that
recovers now and then is not aborted for recoveries that worked.

Units: m, rad, s.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from testbed.control.local_controller import rollouts
from testbed.control.local_costmap import LocalCostmap
from worlds.config import Flag, NonNegativeInt, PositiveFloat, stage
from worlds.lidar import LidarSpec, Scan

# A back-up checks this many control periods of reversing ahead.
BACK_UP_LOOKAHEAD_STEPS = 3

BEHAVIOURS = ("clear_replan", "spin", "wait", "back_up")
Behaviour = Literal["clear_replan", "spin", "wait", "back_up"]


@stage("recovery")
class RecoveryConfig:
    """What the robot does when it cannot make progress.

    Args:
        behaviours: The round robin, tried in this order, one per failure.
        max_retries: Recoveries allowed before the run ends ``aborted`` (nav2's
            ``number_of_retries``); 0 ends the run ``stuck`` at the first failure (the
            loop of earlier versions).
        reset_after_m: Progress along the path after a recovery that resets the count (m).
        spin_rad: Angle of a spin (rad).
        spin_speed_radps: Its turn rate (rad/s).
        back_up_m: Distance of a back-up (m).
        back_up_speed_mps: Its speed (m/s).
        wait_s: Length of a wait (s).
        continue_after_contact: A collision is counted and the run goes on (the robot
            stays where the blocked command left it); otherwise the run ends ``collided``.
    """

    behaviours: tuple[Behaviour, ...] = BEHAVIOURS
    max_retries: NonNegativeInt = 6
    reset_after_m: PositiveFloat = 2.0
    spin_rad: PositiveFloat = math.pi / 2.0
    spin_speed_radps: PositiveFloat = 1.0
    back_up_m: PositiveFloat = 0.3
    back_up_speed_mps: PositiveFloat = 0.1
    wait_s: PositiveFloat = 2.0
    continue_after_contact: Flag = False


class Recoveries:
    """The round robin and its retry count.

    Args:
        config: The behaviours and their parameters.
        radius_m: The robot's disc radius (m), for the back-up's collision check.
        dt_s: Control period (s).
        lidar: The lidar, for where it sits on the robot; ``None``: at the robot's centre.
    """

    def __init__(
        self,
        config: RecoveryConfig,
        radius_m: float,
        dt_s: float,
        lidar: LidarSpec | None = None,
    ) -> None:
        self.config = config
        self.lidar = lidar
        self.radius_m = radius_m
        self.dt_s = dt_s
        self.retries = 0
        self.total = 0
        self._next = 0
        self._baseline_m = 0.0

    @property
    def exhausted(self) -> bool:
        """No retry left (or recoveries are off)."""
        return self.retries >= self.config.max_retries or not self.config.behaviours

    def progress(self, progress_m: float) -> None:
        """The follower's progress now; enough of it since the last recovery resets the count."""
        if progress_m - self._baseline_m >= self.config.reset_after_m:
            self.retries = 0

    def start(self) -> Behaviour:
        """Count a retry and return the next behaviour of the round robin."""
        behaviours = self.config.behaviours
        name = behaviours[self._next % len(behaviours)]
        self._next += 1
        self.retries += 1
        self.total += 1
        return name

    def finished(self, progress_m: float) -> None:
        """A behaviour ended; progress counts from here."""
        self._baseline_m = progress_m

    def commands(self, name: Behaviour) -> list[tuple[float, float]]:
        """The behaviour's velocity commands ``(v, w)``, one per control period, after a stop."""
        cfg = self.config
        if name == "spin":
            n, cmd = (
                math.ceil(cfg.spin_rad / (cfg.spin_speed_radps * self.dt_s) - 1e-9),
                (
                    0.0,
                    cfg.spin_speed_radps,
                ),
            )
        elif name == "wait":
            n, cmd = math.ceil(cfg.wait_s / self.dt_s - 1e-9) - 1, (0.0, 0.0)
        elif name == "back_up":
            n = math.ceil(cfg.back_up_m / (cfg.back_up_speed_mps * self.dt_s) - 1e-9)
            cmd = (-cfg.back_up_speed_mps, 0.0)
        else:
            n, cmd = 0, (0.0, 0.0)
        return [(0.0, 0.0)] + [cmd] * max(0, n)

    def blocked(self, v_mps: float, scan: Scan, window_m: float, resolution_m: float) -> bool:
        """Whether reversing at ``v_mps`` (< 0) for ``BACK_UP_LOOKAHEAD_STEPS`` periods
        would bring the robot within its radius of what ``scan`` sees."""
        if v_mps >= 0.0:
            return False
        arc = rollouts(np.array([v_mps]), np.zeros(1), self.dt_s, BACK_UP_LOOKAHEAD_STEPS)
        costmap = LocalCostmap(scan, window_m, resolution_m, lidar=self.lidar)
        return bool(costmap.clearance(arc).min() < self.radius_m)
