"""Social navigation metrics of a run among people, as HuNavSim and SocNavBench define them.

- distances are between the robot's disc and a person's (centre distance minus both radii);
- zones (HuNavSim ``hunav_evaluator/hunav_metrics.py``): intimate below 0.45 m, personal
  0.45-1.2 m, social 1.2-3.6 m, judged on the nearest person at each step and reported as
  time (s) rather than HuNavSim's share of the run;
- time not moving: steps with linear speed below 0.01 m/s and turn rate below 0.02 rad/s
  (HuNavSim);
- path irregularity (SocNavBench ``metrics_sim_utils.py``): the mean over the steps of the
  absolute angle between the robot's heading and the direction to its goal, here the run's
  last true position (the goal, when the robot reached it).

Pure numpy on a run's arrays; inputs are never edited.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from worlds.se2 import segment_lengths, wrap_angle

# HuNavSim's proxemic zones (m, disc to disc): intimate < 0.45 <= personal < 1.2 <= social < 3.6.
ZONES_M = {"intimate": (0.0, 0.45), "personal": (0.45, 1.2), "social": (1.2, 3.6)}
# Zone codes of :func:`zone_index`: outside every zone, social, personal, intimate.
ZONE_NAMES = ("none", "social", "personal", "intimate")
# HuNavSim's thresholds for "not moving".
STILL_SPEED_MPS = 0.01
STILL_TURN_RADPS = 0.02


@dataclass(frozen=True)
class SocialMetrics:
    """A run's social metrics (see the module docstring); ``None`` where no person was."""

    min_person_distance_m: float | None
    intimate_time_s: float | None
    personal_time_s: float | None
    social_time_s: float | None


def nearest_person_gap(
    robot_xy: NDArray[np.float64],
    people_xy: NDArray[np.float64],
    people_radius_m: NDArray[np.float64],
    robot_radius_m: float,
) -> NDArray[np.float64]:
    """``(T,)`` disc-to-disc distance (m) from the robot to the nearest person at each step
    (``inf`` where nobody is), from ``(T, 2)`` robot and ``(T, P, 2)`` people's centres
    (NaN: absent)."""
    if people_xy.shape[1] == 0:
        return np.full(len(robot_xy), np.inf)
    d = np.hypot(*(people_xy - robot_xy[:, None, :]).transpose(2, 0, 1))
    gap = d - people_radius_m[None, :] - robot_radius_m
    return np.min(np.where(np.isfinite(gap), gap, np.inf), axis=1)


def zone_index(gap_m: float) -> int:
    """The code in :data:`ZONE_NAMES` of a disc-to-disc distance (m)."""
    for code, name in ((3, "intimate"), (2, "personal"), (1, "social")):
        if gap_m < ZONES_M[name][1]:
            return code
    return 0


def social_metrics(
    t_s: NDArray[np.float64],
    robot_xy: NDArray[np.float64],
    people_xy: NDArray[np.float64],
    people_radius_m: NDArray[np.float64],
    robot_radius_m: float,
) -> SocialMetrics:
    """Minimum distance and time per zone; each step counts for the period after it."""
    gap = nearest_person_gap(robot_xy, people_xy, people_radius_m, robot_radius_m)
    if not np.isfinite(gap).any():
        return SocialMetrics(None, None, None, None)
    dt = np.diff(t_s, append=t_s[-1])
    times = {name: float(dt[(gap >= lo) & (gap < hi)].sum()) for name, (lo, hi) in ZONES_M.items()}
    times["intimate"] += float(dt[gap < 0.0].sum())  # overlapping discs are intimate too
    return SocialMetrics(
        min_person_distance_m=float(gap.min()),
        intimate_time_s=times["intimate"],
        personal_time_s=times["personal"],
        social_time_s=times["social"],
    )


def time_not_moving(t_s: NDArray[np.float64], poses: NDArray[np.float64]) -> float:
    """Time (s) the robot's speed stayed below :data:`STILL_SPEED_MPS` and its turn rate below
    :data:`STILL_TURN_RADPS`, from ``(T,)`` stamps and ``(T, 3)`` true poses."""
    if len(t_s) < 2:
        return 0.0
    dt = np.diff(t_s)
    step = segment_lengths(poses)
    turn = np.abs(wrap_angle(np.diff(poses[:, 2])))
    still = (step < STILL_SPEED_MPS * dt) & (turn < STILL_TURN_RADPS * dt)
    return float(dt[still].sum())


def path_irregularity(poses: NDArray[np.float64]) -> float:
    """Mean absolute angle (rad) between heading and the direction to the last position,
    over the steps not yet there (SocNavBench's ``path_irregularity``)."""
    to_goal = poses[-1, :2] - poses[:, :2]
    away = np.hypot(to_goal[:, 0], to_goal[:, 1]) > 0.0
    if not away.any():
        return 0.0
    bearing = np.arctan2(to_goal[away, 1], to_goal[away, 0])
    return float(np.mean(np.abs(wrap_angle(bearing - poses[away, 2]))))
