"""Mitigation policies: what the robot does when its introspection monitor raises a flag.

The monitor (:mod:`testbed.localisation.introspection`) flags steps where the estimate is
likely wrong. A policy turns those flags into actions, logged per step:

- ``none``: nothing (the monitor only logs);
- ``relocalise``: after ``persist_steps`` flagged monitor checks in a row, and only where
  the alignability at the estimate (Nobili's alpha) is at least ``relocalise_min_alpha``,
  add ``relocalise_particles`` particles drawn around the estimate with
  ``relocalise_std`` (along and across its heading) to the filter, carrying
  ``relocalise_share`` of the weight (AMCL's random-particle injection, but local and on
  the monitor's flag rather than global on a drop of the likelihood, which in a
  warehouse of look-alike aisles lands on the wrong one); then wait
  ``relocalise_cooldown_s``. The current particles stay, so a false alarm costs little:
  the next scans weigh the old and the new hypotheses alike (restarting the filter
  instead, as this policy first did, threw the right hypothesis away with the wrong
  ones). The alignability gate acts where
  a scan can tell places apart (an aisle's end, a junction), not inside an aisle, where
  every spot along it matches the scan as well and fresh particles only spread the
  estimate further along it;
- ``slow_down``: while flagged (and ``hold_s`` after the last flag), scale the commands
  by ``slow_factor``: more scans per metre for the filter, less distance driven on a bad
  estimate;
- ``replan_via_alignable``: on a flag, replan from the estimate to the point
  ``replan_ahead_m`` further along the path through high-alignability cells (grid A* on
  the alignability cost with weight ``replan_weight``), then follow the rest of the path;
  at most once per ``cooldown_s``;
- ``dead_reckon``: acts on the monitor's prediction instead of its flag. Where Nobili's
  alpha at the estimate is below ``dead_reckon_max_alpha`` (inside a featureless aisle,
  where no scan fixes the position along the direction of travel) the along-heading
  position follows the odometry: from where the space became degenerate, each check adds
  the odometry's displacement since the last check, turned by the estimate's heading,
  to a reference point, whose across-heading position is the estimate's (the walls fix
  that, and the heading). When the estimate is more than ``dead_reckon_tolerance_m``
  along its heading from the reference, the filter restarts at the reference with
  ``dead_reckon_std`` (along, across, yaw). The filter's odometry noise (nav2's alphas)
  lets its cloud drift along an aisle; the odometry itself drifts less. The
  degeneracy-aware estimation of Zhang, Kaess and Singh (ICRA 2016) does the same: in
  the directions the measurements do not constrain, keep the motion prior. Leaving the
  degenerate space hands the position back to the filter.

:class:`Mitigation` holds the policy's state; the loop reads :attr:`Mitigation.speed_scale`
every command and calls :meth:`Mitigation.observe` with each monitor check.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Annotated, Literal, get_args

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, Strict

from testbed.control.pure_pursuit import PurePursuit
from worlds.config import Count, NonNegativeFloat, PositiveFloat, Probability, stage
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.se2 import relative, segment_lengths

# A fraction strictly between 0 and 1.
Share = Annotated[float, Strict(), Field(gt=0.0, lt=1.0)]

Policy = Literal["none", "relocalise", "slow_down", "replan_via_alignable", "dead_reckon"]
POLICIES: tuple[str, ...] = get_args(Policy)

# ``relocalise(pose, cov)``: add hypotheses around a pose to the localiser.
Relocalise = Callable[[NDArray[np.float64], NDArray[np.float64]], None]
# ``replan(estimate)``: a new path from the estimate (see the module docstring).
Replan = Callable[[NDArray[np.float64]], bool]


@stage("mitigation")
class MitigationConfig:
    """The policy that acts on the monitor's flag (needs ``monitor.enabled``).

    Args:
        policy: One of :data:`POLICIES`.
        persist_steps: Consecutive flagged checks before ``relocalise`` acts.
        relocalise_std: Standard deviations ``(along_m, across_m, yaw_rad)`` of the
            particles a relocalisation draws around the estimate, along and across its
            heading: where a scan cannot pin the pose down (a corridor) odometry drift
            piles up along the direction of travel.
        relocalise_particles: Particles a relocalisation adds.
        relocalise_share: Their total weight, in ``(0, 1)``, the current particles keeping
            the rest.
        relocalise_min_alpha: Least Nobili alpha at the estimate (share of beams that
            constrain the weakest direction) for ``relocalise`` to act.
        relocalise_cooldown_s: Least time between two relocalisations (s).
        cooldown_s: Least time between two replans (s).
        slow_factor: Command scale while ``slow_down`` is active.
        hold_s: ``slow_down`` stays active this long after the last flag (s).
        replan_ahead_m: How far along the path the replan rejoins it (m).
        replan_weight: Weight of the alignability cost in the replan's objective.
        dead_reckon_max_alpha: ``dead_reckon`` follows the odometry where Nobili's alpha
            at the estimate is below this.
        dead_reckon_tolerance_m: ``dead_reckon`` restarts the filter when the estimate
            is this far along its heading from the odometry's reference (m).
        dead_reckon_std: Standard deviations ``(along_m, across_m, yaw_rad)`` of that
            restart's particles around the reference.
    """

    policy: Policy = "none"
    persist_steps: Count = 3
    relocalise_std: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = (3.0, 1.0, 0.15)
    relocalise_particles: Count = 1500
    relocalise_share: Share = 0.5
    relocalise_min_alpha: Probability = 0.1
    relocalise_cooldown_s: NonNegativeFloat = 3.0
    cooldown_s: NonNegativeFloat = 10.0
    slow_factor: PositiveFloat = 0.4
    hold_s: NonNegativeFloat = 3.0
    replan_ahead_m: PositiveFloat = 8.0
    replan_weight: NonNegativeFloat = 20.0
    dead_reckon_max_alpha: Probability = 0.1
    dead_reckon_tolerance_m: NonNegativeFloat = 0.2
    dead_reckon_std: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = (0.05, 0.05, 0.02)


class Mitigation:
    """A policy's state over one run.

    Args:
        config: The policy.
        relocalise: Adds hypotheses around a pose to the localiser (``relocalise``).
        replan: Replans from the estimate (``replan_via_alignable``); returns whether a
            new path was set.
        restart: Restarts the localiser around a pose (``dead_reckon``).
    """

    def __init__(
        self,
        config: MitigationConfig,
        relocalise: Relocalise | None = None,
        replan: Replan | None = None,
        restart: Relocalise | None = None,
    ) -> None:
        self.config = config
        self._relocalise = relocalise
        self._replan = replan
        self._restart = restart
        # dead_reckon: the reference point (world frame) and the last check's odometry
        # pose and estimated heading; None outside degenerate space.
        self._reference: NDArray[np.float64] | None = None
        self._last_odom = np.zeros(3)
        self._last_yaw = 0.0
        self._streak = 0
        self._last_act_s = -math.inf
        self._last_flag_s = -math.inf
        self.speed_scale = 1.0

    def observe(
        self,
        t_s: float,
        flagged: bool,
        estimate: NDArray[np.float64],
        cov: NDArray[np.float64],
        alpha: float = 1.0,
        odom_pose: NDArray[np.float64] | None = None,
    ) -> str:
        """Take one monitor check; returns the action taken (``""`` for none).

        Args:
            t_s: The step's time (s).
            flagged: The monitor's flag.
            estimate: ``(3,)`` the current estimate (world frame).
            cov: ``(3, 3)`` its covariance.
            alpha: Nobili's alpha at the estimate (the monitor's alignability).
            odom_pose: ``(3,)`` the odometry pose (odometry frame); ``dead_reckon``
                needs it.
        """
        cfg = self.config
        if cfg.policy == "dead_reckon":
            return self._dead_reckon(estimate, alpha, odom_pose)
        self._streak = self._streak + 1 if flagged else 0
        if flagged:
            self._last_flag_s = t_s
        since = t_s - self._last_act_s
        if cfg.policy == "slow_down":
            active = t_s - self._last_flag_s <= cfg.hold_s
            was = self.speed_scale < 1.0
            self.speed_scale = cfg.slow_factor if active else 1.0
            return "slow_down" if active and not was else ""
        relocalise = cfg.policy == "relocalise" and self._relocalise is not None
        alignable = alpha >= cfg.relocalise_min_alpha
        cooled = since >= cfg.relocalise_cooldown_s
        if relocalise and self._streak >= cfg.persist_steps and cooled and alignable:
            self._relocalise(estimate, heading_cov(estimate[2], cfg.relocalise_std))
            self._last_act_s, self._streak = t_s, 0
            return "relocalise"
        replan = cfg.policy == "replan_via_alignable" and self._replan is not None
        if replan and flagged and since >= cfg.cooldown_s and self._replan(estimate):
            self._last_act_s = t_s
            return "replan"
        return ""

    def _dead_reckon(
        self, estimate: NDArray[np.float64], alpha: float, odom_pose: NDArray[np.float64] | None
    ) -> str:
        """``dead_reckon``'s check (see the module docstring)."""
        cfg = self.config
        if self._restart is None or odom_pose is None or alpha >= cfg.dead_reckon_max_alpha:
            self._reference = None
            return ""
        odom = np.asarray(odom_pose, dtype=float)
        yaw = float(estimate[2])
        if self._reference is None:
            self._reference = np.array(estimate[:2], dtype=float)
            self._last_odom, self._last_yaw = odom, yaw
            return ""
        step = relative(self._last_odom, odom)
        c, s = math.cos(self._last_yaw), math.sin(self._last_yaw)
        moved = self._reference + np.array([c * step[0] - s * step[1], s * step[0] + c * step[1]])
        along = np.array([math.cos(yaw), math.sin(yaw)])
        gap = float((moved - estimate[:2]) @ along)
        self._reference = estimate[:2] + gap * along
        self._last_odom, self._last_yaw = odom, yaw
        if abs(gap) <= cfg.dead_reckon_tolerance_m:
            return ""
        pose = np.array([*self._reference, yaw])
        self._restart(pose, heading_cov(yaw, cfg.dead_reckon_std))
        return "dead_reckon"


def heading_cov(yaw_rad: float, std: tuple[float, float, float]) -> NDArray[np.float64]:
    """``(3, 3)`` world-frame covariance of ``std = (along_m, across_m, yaw_rad)`` along
    and across the heading ``yaw_rad``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rot @ np.diag(np.square(std)) @ rot.T


def alignable_replanner(
    follower: PurePursuit,
    grid: OccupancyGrid,
    cost: NDArray[np.float64],
    ahead_m: float,
    weight: float,
    radius_m: float,
) -> Replan:
    """``replan(estimate)`` for ``replan_via_alignable``: grid A* from the estimate to the
    path point ``ahead_m`` beyond the follower's projection on ``cost`` (the alignability
    cost map on ``grid``: low alignability, high cost) with ``weight``, then the rest of
    the path. Returns ``False`` (path unchanged) when no plan is found."""
    from planners.grid_reference import grid_plan  # numba A*: imported only when used

    def replan(estimate: NDArray[np.float64]) -> bool:
        rest = follower.remaining_path()
        arc = np.r_[0.0, np.cumsum(segment_lengths(rest))]
        if arc[-1] <= ahead_m:
            return False
        k = int(np.searchsorted(arc, ahead_m))
        try:
            plan = grid_plan(
                grid, estimate[:2], rest[k], cost, weight=weight, robot_radius_m=radius_m
            )
        except InputError:
            return False
        if not plan.solved:
            return False
        follower.set_path(np.vstack([plan.waypoints_xy, rest[k + 1 :]]))
        return True

    return replan
