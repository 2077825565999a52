"""The env's flat observation: normalised lidar ranges, the goal from the estimate, its
uncertainty (the layout is in :mod:`testbed.gym.env`'s docstring)."""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

# Number of observation entries after the lidar ranges (goal distance, cos, sin, two stds).
OBS_EXTRA = 5
# A position std of this many metres saturates the uncertainty entry of the observation:
# beyond it the robot is lost, and how lost no longer matters to a policy (m).
UNCERTAINTY_SCALE_M = 2.0


def observation(
    ranges_m: NDArray[np.float64],
    max_range_m: float,
    pose_estimate: NDArray[np.float64],
    cov: NDArray[np.float64],
    goal_xy: NDArray[np.float64],
    distance_scale_m: float,
) -> NDArray[np.float32]:
    """The flat observation (see the module docstring for the layout).

    Args:
        ranges_m: ``(B,)`` lidar ranges (m); ``inf`` no return, ``nan`` dropped.
        max_range_m: The lidar's maximum range (m).
        pose_estimate: ``(3,)`` estimated pose, world frame (m, m, rad).
        cov: ``(3, 3)`` covariance of the estimate (m^2, rad^2).
        goal_xy: ``(2,)`` goal, world frame (m).
        distance_scale_m: Goal distances are divided by this and clipped to 1 (m).

    Returns:
        ``(B + 5,)`` float32, a new array.
    """
    x, y, yaw = pose_estimate.tolist()
    gx, gy = goal_xy.tolist()
    dx, dy = gx - x, gy - y
    c, s = math.cos(yaw), math.sin(yaw)
    bearing = math.atan2(-s * dx + c * dy, c * dx + s * dy)
    (a, b, _), (_, d, _), (_, _, var_yaw) = cov.tolist()
    worst_var = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)
    out = np.empty(len(ranges_m) + OBS_EXTRA, np.float32)
    _fill_observation(
        np.asarray(ranges_m, dtype=np.float64),
        max_range_m,
        min(math.hypot(dx, dy) / distance_scale_m, 1.0),
        math.cos(bearing),
        math.sin(bearing),
        min(math.sqrt(max(worst_var, 0.0)) / UNCERTAINTY_SCALE_M, 1.0),
        min(math.sqrt(max(var_yaw, 0.0)) / math.pi, 1.0),
        out,
    )
    return out


@numba.njit(cache=True)
def _fill_observation(
    ranges_m, max_range_m, goal_distance, cos_bearing, sin_bearing, u_xy, u_yaw, out
):
    """Write :func:`observation`'s entries into ``out``: each range as
    ``np.fmin(r, max_range_m) / max_range_m`` (no-returns and dropped beams, ``nan``, read
    the maximum range), divided in float64 and rounded once to float32, then the five
    extras (computed by the caller in Python's ``math``, rounded to float32 here)."""
    n = ranges_m.size
    for i in range(n):
        r = ranges_m[i]
        out[i] = (max_range_m if (r != r or r > max_range_m) else r) / max_range_m
    out[n] = goal_distance
    out[n + 1] = cos_bearing
    out[n + 2] = sin_bearing
    out[n + 3] = u_xy
    out[n + 4] = u_yaw
