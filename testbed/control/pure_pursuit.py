"""Pure-pursuit path following for a differential-drive (unicycle) robot.

:class:`PurePursuit` steers on a pose *estimate* handed to it every step (in the closed
loop, the localiser's estimate); it never sees the simulator or the true pose. Each
:meth:`PurePursuit.command` is the classic algorithm (Coulter, *Implementation of the
Pure Pursuit Path Tracking Algorithm*, CMU-RI-TR-92-01, 1992):

1. project the estimate on the path, searching forward from the last projection only;
2. take the point ``lookahead_m`` further along the path (clamped to its end);
3. express that point in the robot frame: bearing ``alpha``, distance ``d``;
4. steer on the circle through both points: curvature ``kappa = 2 sin(alpha) / d``;
5. ``w = v kappa``, with ``v`` lowered so that ``|w| <= max_turn_radps`` keeps ``kappa``.

A point far off the heading makes the robot turn on the spot first; the speed ramps down
over the last ``slowdown_m`` of the path. The follower keeps only its projection and the
stuck timer. :func:`follow` is a small driver that closes the loop with a
:class:`~testbed.sim.simulator.Simulator`.

Frames: poses ``(x, y, yaw)`` and path points are in the world frame (m, rad); ``v`` is
forward speed (m/s), ``w`` counter-clockwise turn rate (rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, ValidationInfo, field_validator

from worlds.config import PositiveFloat, stage
from worlds.errors import InputError
from worlds.se2 import segment_lengths

# Consecutive path points closer than this are one point (m).
DUPLICATE_POINT_M = 1e-9

# Below this distance to the lookahead point its bearing is meaningless; the curvature
# uses this floor instead of dividing by (almost) zero (m).
MIN_LOOKAHEAD_DISTANCE_M = 1e-6

# Rounding allowance when turning max_time_s / dt_s into a whole number of steps.
TIME_ROUNDING_STEPS = 1e-9


@stage("control")
class PursuitConfig:
    """Tuning of the pure-pursuit follower and the time limit of a drive.

    Args:
        lookahead_m: Arc length from the projection to the pursued point (m). Longer is
            smoother and cuts corners more; about three robot diameters is a good start.
        max_speed_mps: Cruise speed (m/s).
        max_turn_radps: Turn-rate limit (rad/s); at cruise speed it bounds the turning
            radius below by ``max_speed_mps / max_turn_radps``.
        min_speed_mps: Speed floor of the slow-down near the goal (m/s), so the robot
            still arrives; at most ``max_speed_mps``. The turn limit can still lower ``v``.
        slowdown_m: Remaining path length over which the speed ramps linearly from
            ``max_speed_mps`` down to ``min_speed_mps`` (m).
        goal_tolerance_m: Done when the estimate is this close to the path's last point
            (and the projection is within ``lookahead_m`` of the end) (m).
        rotate_in_place_rad: Turn on the spot (``v = 0``) while the pursued point's
            bearing exceeds this (rad), in ``(0, pi]``; the default is 60 degrees.
        stuck_distance_m: Progress along the path (m) that must be made within
            ``stuck_time_s``, or the follower reports stuck.
        stuck_time_s: See ``stuck_distance_m`` (s); longer than a half turn on the spot
            (``pi / max_turn_radps``) so an initial rotation is not taken for being stuck.
        projection_window_m: How far beyond the current progress the projection may move
            in one command (m). It keeps a path that passes close to itself (a hairpin)
            from being short-cut; it must exceed one step's travel.
        max_time_s: A drive stops with ``timed_out`` after this long (s).
    """

    lookahead_m: PositiveFloat = 0.8
    max_speed_mps: PositiveFloat = 0.5
    max_turn_radps: PositiveFloat = 1.0
    min_speed_mps: PositiveFloat = 0.1
    slowdown_m: PositiveFloat = 1.0
    goal_tolerance_m: PositiveFloat = 0.2
    rotate_in_place_rad: Annotated[PositiveFloat, Field(le=math.pi)] = math.pi / 3.0
    stuck_distance_m: PositiveFloat = 0.1
    stuck_time_s: PositiveFloat = 10.0
    projection_window_m: PositiveFloat = 2.0
    max_time_s: PositiveFloat = 600.0

    @field_validator("min_speed_mps")
    @classmethod
    def _min_at_most_max(cls, value: float, info: ValidationInfo) -> float:
        if "max_speed_mps" in info.data and value > info.data["max_speed_mps"]:
            raise ValueError(f"exceeds max_speed_mps {info.data['max_speed_mps']} m/s")
        return value


@dataclass(frozen=True)
class Command:
    """One velocity command and what the follower knew when it made it.

    Args:
        v_mps: Forward speed (m/s), ``0 <= v <= max_speed_mps``.
        w_radps: Turn rate (rad/s), ``|w| <= max_turn_radps``.
        done: The estimate is within ``goal_tolerance_m`` of the goal (``v = w = 0``).
        stuck: Less than ``stuck_distance_m`` of progress in the last ``stuck_time_s``
            (``v = w = 0``).
        progress_m: Arc length of the estimate's projection on the path (m); never
            decreases between :meth:`PurePursuit.reset` calls.
        cross_track_m: Distance from the estimate to its projection (m).
        lookahead_xy: ``(2,)`` world point pursued (m).
    """

    v_mps: float
    w_radps: float
    done: bool
    stuck: bool
    progress_m: float
    cross_track_m: float
    lookahead_xy: NDArray[np.float64]


class PurePursuit:
    """Pure-pursuit follower of a polyline path.

    Args:
        path_xy: ``(K, 2)`` world waypoints (m), ``K >= 2`` after consecutive duplicates
            are removed. The follower does not turn to a final yaw.
        config: Tuning; defaults when ``None``.

    Raises:
        InputError: The path is malformed, not finite or has fewer than two distinct points
            (field ``path_xy``).
    """

    def __init__(self, path_xy: ArrayLike, config: PursuitConfig | None = None) -> None:
        self.config = PursuitConfig() if config is None else config
        self.set_path(path_xy)

    def set_path(self, path_xy: ArrayLike) -> None:
        """Follow a new path from its start (a replan): the projection and timer restart.

        Raises:
            InputError: As the constructor.
        """
        pts = _as_path(path_xy)
        self.path_xy = pts
        self._start = pts[:-1]  # (S, 2) segment starts
        self._delta = np.diff(pts, axis=0)  # (S, 2) segment vectors
        self._seg_len = np.hypot(self._delta[:, 0], self._delta[:, 1])  # (S,)
        self._seg_arc = np.concatenate([[0.0], np.cumsum(self._seg_len)[:-1]])  # (S,) start arcs
        self.length_m = float(self._seg_arc[-1] + self._seg_len[-1])
        self._goal = tuple(self.path_xy[-1].tolist())
        self.reset()

    def reset(self) -> None:
        """Forget the projection and the stuck timer (start the path again)."""
        self._segment = 0
        self._progress_m = 0.0
        self._anchor_progress_m = 0.0
        self._anchor_t_s: float | None = None
        self._last_t_s: float | None = None

    @property
    def progress_m(self) -> float:
        """Arc length of the last projection (m)."""
        return self._progress_m

    def remaining_path(self) -> NDArray[np.float64]:
        """``(K, 2)`` the path from the last projection to the end (world frame, m)."""
        start = self._point_at(self._progress_m)
        rest = self.path_xy[self._segment + 1 :]
        return np.vstack([start, rest])

    def restart_stuck_timer(self) -> None:
        """Count the time without progress from the next command on (after a recovery)."""
        self._anchor_t_s = None

    def command(self, estimate_pose: ArrayLike, t_s: float) -> Command:
        """The velocity command for one pose estimate.

        Args:
            estimate_pose: ``(3,)`` estimated world pose ``(x, y, yaw)`` (m, m, rad).
            t_s: Time of the estimate (s); must not decrease between calls.

        Returns:
            The command; ``done`` or ``stuck`` come with ``v = w = 0``.
        """
        # Python floats from here on: the same IEEE operations as on numpy's scalars,
        # without their per-operation overhead.
        x, y, yaw = _as_pose(estimate_pose).tolist()
        t_s = self._check_time(t_s)
        cfg = self.config
        # 1. Project on the path, forward of the last projection only.
        progress, cross_track = self._project(x, y)
        goal_x, goal_y = self._goal
        remaining = self.length_m - progress
        to_goal = _hypot(goal_x - x, goal_y - y)
        # 2. The pursued point, lookahead_m further along (the goal once that is closer).
        target = self._point_at(min(progress + cfg.lookahead_m, self.length_m))
        target_x, target_y = target.tolist()
        stuck = self._update_stuck(progress, t_s)
        done = to_goal <= cfg.goal_tolerance_m and remaining <= cfg.lookahead_m

        def make(v: float, w: float) -> Command:
            return Command(v, w, done, stuck and not done, progress, cross_track, target)

        if done or stuck:
            return make(0.0, 0.0)
        # 3. The pursued point in the robot frame.
        dx, dy = target_x - x, target_y - y
        c, s = math.cos(yaw), math.sin(yaw)
        alpha = math.atan2(-s * dx + c * dy, c * dx + s * dy)
        distance = max(math.hypot(dx, dy), MIN_LOOKAHEAD_DISTANCE_M)
        if abs(alpha) > cfg.rotate_in_place_rad:
            return make(0.0, math.copysign(cfg.max_turn_radps, alpha))
        # 4. Curvature of the circle through the robot and the pursued point.
        kappa = 2.0 * math.sin(alpha) / distance
        # 5. Speed ramps down near the goal; the turn limit lowers it to keep kappa.
        ramp = min(1.0, remaining / cfg.slowdown_m)
        v = max(cfg.min_speed_mps, cfg.max_speed_mps * ramp)
        if abs(v * kappa) > cfg.max_turn_radps:
            v = cfg.max_turn_radps / abs(kappa)
        w = min(max(v * kappa, -cfg.max_turn_radps), cfg.max_turn_radps)
        return make(v, w)

    def _check_time(self, t_s: float) -> float:
        t = float(t_s)
        if not math.isfinite(t):
            raise InputError(f"must be finite, got {t_s!r}", field="t_s")
        if self._last_t_s is not None and t < self._last_t_s:
            raise InputError(
                f"time went back from {self._last_t_s} s to {t} s",
                field="t_s",
                hint="call reset() before following the path again",
            )
        self._last_t_s = t
        return t

    def _project(self, x: float, y: float) -> tuple[float, float]:
        """Closest path point at or beyond the current progress, within the window.

        Updates the segment index and the progress; returns ``(progress_m, distance_m)``.
        """
        self._segment, progress, distance = _project_on(
            self._start,
            self._delta,
            self._seg_len,
            self._seg_arc,
            self._segment,
            self._progress_m,
            self.config.projection_window_m,
            x,
            y,
        )
        self._progress_m = max(self._progress_m, progress)
        return self._progress_m, distance

    def _point_at(self, arc_m: float) -> NDArray[np.float64]:
        """The ``(2,)`` path point at arc length ``arc_m`` (clamped to the path)."""
        point = np.array(_point_on(self._start, self._delta, self._seg_len, self._seg_arc, arc_m))
        point.setflags(write=False)
        return point

    def _update_stuck(self, progress_m: float, t_s: float) -> bool:
        """Restart the timer on enough progress; stuck once it runs past ``stuck_time_s``."""
        cfg = self.config
        if self._anchor_t_s is None or progress_m - self._anchor_progress_m > cfg.stuck_distance_m:
            self._anchor_progress_m, self._anchor_t_s = progress_m, t_s
        return t_s - self._anchor_t_s >= cfg.stuck_time_s


# The projection and the path point, compiled: each runs every control step on a few
# segments, where numpy's per-call overhead was most of the follower's time. The numbers
# are numpy's bit for bit (the same float operations in the same order; numba's hypot is
# C's, as numpy's is).


@numba.njit(cache=True)
def _hypot(x: float, y: float) -> float:
    return math.hypot(x, y)


@numba.njit(cache=True)
def _project_on(start, delta, seg_len, seg_arc, lo, progress, window, x, y):
    """``(segment, progress, distance)`` of the closest point of segments ``lo`` to the
    last one starting within ``window`` of ``progress`` (at least segment ``lo``), no
    point of which lies below ``progress`` (the progress not yet raised to the old one)."""
    hi = max(lo + 1, np.searchsorted(seg_arc, progress + window, side="right"))
    best_k, best_dist, best_progress = lo, np.inf, 0.0
    for k in range(lo, hi):
        n = seg_len[k]
        # Segment parameters below the current progress are out of bounds (no going back).
        t_min = min(max((progress - seg_arc[k]) / n, 0.0), 1.0)
        dot = (x - start[k, 0]) * delta[k, 0] + (y - start[k, 1]) * delta[k, 1]
        t = min(max(dot / (n * n), t_min), 1.0)
        dist = math.hypot(start[k, 0] + t * delta[k, 0] - x, start[k, 1] + t * delta[k, 1] - y)
        if dist < best_dist or k == lo:  # the first of equal distances, as argmin
            best_k, best_dist, best_progress = k, dist, seg_arc[k] + t * n
    return best_k, best_progress, best_dist


@numba.njit(cache=True)
def _point_on(start, delta, seg_len, seg_arc, arc_m):
    """``(x, y)`` of the path point at arc length ``arc_m`` (clamped to the path)."""
    i = max(np.searchsorted(seg_arc, arc_m, side="right") - 1, 0)
    t = min(max((arc_m - seg_arc[i]) / seg_len[i], 0.0), 1.0)
    return start[i, 0] + t * delta[i, 0], start[i, 1] + t * delta[i, 1]


def _as_path(path_xy: ArrayLike) -> NDArray[np.float64]:
    """Validate a ``(K, 2)`` path and drop consecutive duplicate points."""
    try:
        pts = np.array(path_xy, dtype=float)
    except (TypeError, ValueError):
        raise InputError("path points must be numbers (x, y)", field="path_xy") from None
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError(f"path must have shape (K, 2), got {pts.shape}", field="path_xy")
    if not np.all(np.isfinite(pts)):
        raise InputError("path contains NaN or infinite values", field="path_xy")
    if len(pts) > 0:
        step = segment_lengths(pts)
        pts = pts[np.concatenate([[True], step > DUPLICATE_POINT_M])]
    if len(pts) < 2:
        raise InputError(
            f"path needs at least two distinct points, got {len(pts)}",
            field="path_xy",
            hint="a path to the current position needs no following",
        )
    pts.setflags(write=False)
    return pts


def _as_pose(pose: ArrayLike) -> NDArray[np.float64]:
    q = np.array(pose, dtype=float)  # a copy: the caller may reuse its array
    if q.shape != (3,) or not np.all(np.isfinite(q)):
        raise InputError(
            f"estimate must be a finite (3,) pose (x, y, yaw), got shape {q.shape}",
            field="estimate_pose",
        )
    return q
