"""Real people as actors: trajectory files replayed into a world, interpolated in time.

:class:`ReplayedTracks` is an :class:`~testbed.sim.actors.Actors` for the simulator. Each
file of ``actors.replay`` (:class:`~testbed.sim.actor_config.ReplaySpec`) is read with
:func:`~testbed.io.trajectories.read_tracks` and placed by its transform
(:func:`place_tracks`): positions turned by ``yaw_rad`` about the file's origin and moved by
``offset_m``, the file's clock started at ``time_offset_s`` of simulated time and run
``time_scale`` times as fast. At a simulated time each person is linearly interpolated
between the two of its rows around it (:func:`sample_tracks`, one ``searchsorted`` for the
people present); a person exists from its first row to its last and is absent (NaN, as in
:class:`~testbed.sim.records.ActorTracks`) before and after, so people appear and
disappear with their tracks. Their velocity is that of the segment they are on.

Real people walk where the world's map may hold an obstacle (a transform slightly off, a
doorway the map closes). Such rows are kept, as recorded: :func:`in_obstacle_report`
counts the rows whose centre falls on an occupied cell and :class:`ReplayedTracks` warns
once with the counts and the first time; a run's ``summary.json`` counts the person-steps
(``person_steps_in_obstacles``). A row outside the world's bounds is an
:class:`~worlds.errors.InputError` naming the file's transform.

Replayed people do not react to the robot or to each other (they did what they did); the
robot can still run into them, and a person that walks into the robot is a contact.
Nothing here is random: the same files and transforms give the same people on every run.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from testbed.io.trajectories import Tracks, read_tracks
from testbed.sim.actor_config import ActorsSpec, ReplaySpec
from testbed.sim.records import ActorFrame
from worlds.errors import InputError
from worlds.grid import OCCUPIED, OccupancyGrid
from worlds.world import World


class ReplayInObstacleWarning(UserWarning):
    """Replayed people whose positions fall inside the world's obstacles."""


@dataclass(frozen=True)
class InObstacleReport:
    """Rows of replayed tracks whose centre lies on an occupied cell of the map.

    Args:
        rows: How many rows (person samples) fall in an obstacle.
        people: How many people have at least one such row.
        total_rows: All rows replayed.
        first_s: Simulated time of the first such row (s); ``None`` without any.
        first_id: That row's person (index into the replay's people).
    """

    rows: int
    people: int
    total_rows: int
    first_s: float | None
    first_id: int | None

    def message(self) -> str:
        """One line for a warning."""
        return (
            f"{self.rows} of {self.total_rows} replayed positions ({self.people} people) "
            f"fall inside obstacles of the map, the first at t = {self.first_s:.2f} s "
            f"(person {self.first_id})"
        )


def place_tracks(tracks: Tracks, spec: ReplaySpec) -> tuple[NDArray, NDArray]:
    """``(N,)`` simulated times (s) and ``(N, 2)`` world positions (m) of a file's rows under
    ``spec``'s transform (see :class:`~testbed.sim.actor_config.ReplaySpec`)."""
    c, s = np.cos(spec.yaw_rad), np.sin(spec.yaw_rad)
    x, y = tracks.xy_m[:, 0], tracks.xy_m[:, 1]
    xy = np.column_stack([c * x - s * y, s * x + c * y]) + np.asarray(spec.offset_m)
    t0 = float(tracks.t_s.min()) if len(tracks) else 0.0
    return spec.time_offset_s + (tracks.t_s - t0) / spec.time_scale, xy


def sample_tracks(
    key: NDArray[np.float64],
    t_s: NDArray[np.float64],
    xy: NDArray[np.float64],
    first: NDArray[np.int64],
    last: NDArray[np.int64],
    t0_s: float,
    stride_s: float,
    t: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Everybody's position and velocity at simulated time ``t``, by linear interpolation.

    Args:
        key: ``(N,)`` sort key of the rows: ``t_s - t0_s + person * stride_s``, ascending
            (rows sorted by person, then time).
        t_s: ``(N,)`` the rows' simulated times (s).
        xy: ``(N, 2)`` their positions (m).
        first: ``(P,)`` each person's first row; ``last``: ``(P,)`` its last.
        t0_s: The rows' earliest time (s).
        stride_s: The key's spacing between people: more than 1 s beyond the rows' span.
        t: When (s).

    Returns:
        ``(P, 2)`` positions (NaN for a person before its first or after its last row) and
        ``(P, 2)`` velocities (m/s; that of the segment a person is on, 0 on a lone row).
    """
    pos = np.full((len(first), 2), np.nan)
    vel = np.zeros((len(first), 2))
    here = np.flatnonzero((t >= t_s[first]) & (t <= t_s[last]))
    first, last = first[here], last[here]
    # Clamped into the rows' span, a query never reaches the next person's keys.
    tq = min(max(t - t0_s, 0.0), stride_s - 1.0)
    j = np.searchsorted(key, tq + here * stride_s, side="right") - 1
    a = np.clip(j, first, np.maximum(last - 1, first))
    b = np.minimum(a + 1, last)
    dt = t_s[b] - t_s[a]
    moving = dt > 0.0
    step = np.where(moving, dt, 1.0)
    w = np.clip(np.where(moving, (t - t_s[a]) / step, 0.0), 0.0, 1.0)
    pos[here] = xy[a] + w[:, None] * (xy[b] - xy[a])
    vel[here] = np.where(moving[:, None], (xy[b] - xy[a]) / step[:, None], 0.0)
    return pos, vel


def in_obstacle_report(
    t_s: NDArray[np.float64],
    person: NDArray[np.int64],
    xy: NDArray[np.float64],
    grid: OccupancyGrid,
) -> InObstacleReport:
    """Which of ``(N,)`` rows (times, person indices, ``(N, 2)`` positions) lie on occupied
    cells of ``grid``."""
    inside = grid.values_at(xy) == OCCUPIED
    if not inside.any():
        return InObstacleReport(0, 0, len(t_s), None, None)
    k = int(np.flatnonzero(inside)[np.argmin(t_s[inside])])
    return InObstacleReport(
        int(inside.sum()), len(np.unique(person[inside])), len(t_s), float(t_s[k]), int(person[k])
    )


def tracks_in_obstacles(
    t_s: NDArray[np.float64], people_xy: NDArray[np.float64], grid: OccupancyGrid
) -> InObstacleReport:
    """:func:`in_obstacle_report` of a run's ``(T, P, 2)`` tracks at ``(T,)`` times (NaN:
    absent), a row per person present at a step."""
    present = np.isfinite(people_xy[..., 0])
    steps, person = np.nonzero(present)
    return in_obstacle_report(t_s[steps], person, people_xy[present], grid)


class ReplayedTracks:
    """People replayed from trajectory files (see the module docstring).

    Args:
        spec: The ``actors:`` section (its ``replay`` files and ``radius_m``).
        world: The world the files are placed into (its bounds).
        grid: The robot's map, for the in-obstacle report.
        source: The spec's file, for error messages.

    Raises:
        InputError: A file :func:`~testbed.io.trajectories.read_tracks` rejects, or a
            transform that puts a row outside the world's bounds.
    """

    def __init__(
        self, spec: ActorsSpec, world: World, grid: OccupancyGrid, source: str | None = None
    ) -> None:
        times, places, people = [], [], []
        n_people = 0
        for i, item in enumerate(spec.replay):
            tracks = read_tracks(
                item.file,
                item.columns,
                frame_period_s=item.frame_period_s,
                time_unit_s=item.time_unit_s,
                length_unit_m=item.length_unit_m,
            )
            t, xy = place_tracks(tracks, item)
            _check_inside(world, xy, tracks, f"actors.replay.{i}.offset_m", source)
            rank = np.unique(tracks.ids, return_inverse=True)[1].reshape(-1)
            times.append(t)
            places.append(xy)
            people.append(rank + n_people)
            n_people += len(tracks.people)
        t_s = np.concatenate(times) if times else np.zeros(0)
        self._xy = np.concatenate(places) if places else np.zeros((0, 2))
        person = np.concatenate(people) if people else np.zeros(0, dtype=np.int64)
        self._t_s = t_s
        self._t0 = float(t_s.min()) if len(t_s) else 0.0
        self._stride = (float(t_s.max()) - self._t0 if len(t_s) else 0.0) + 2.0
        self._key = t_s - self._t0 + person * self._stride
        self._first = np.searchsorted(person, np.arange(n_people), side="left")
        self._last = np.searchsorted(person, np.arange(n_people), side="right") - 1
        self._radius = np.full(n_people, spec.radius_m)
        self.report = in_obstacle_report(t_s, person, self._xy, grid)
        if self.report.rows:
            warnings.warn(self.report.message(), ReplayInObstacleWarning, stacklevel=2)
        # Simulated time as (start of this period, period, steps since).
        self._clock = (0.0, 0.0, 0)
        self._frame: ActorFrame | None = None

    @property
    def n_people(self) -> int:
        """Everybody the files hold (present or not)."""
        return len(self._first)

    @property
    def frame(self) -> ActorFrame:
        if self._frame is None:
            raise RuntimeError("call ReplayedTracks.reset before reading its frame")
        return self._frame

    def reset(self, robot_xy: NDArray[np.float64], seed: int | None = None) -> ActorFrame:
        """Back to simulated time 0 (the replay has no randomness: ``seed`` is unused)."""
        self._clock = (0.0, 0.0, 0)
        self._frame = self._at(0.0)
        return self._frame

    def step(
        self, dt_s: float, robot_xy: NDArray[np.float64], robot_vel: NDArray[np.float64]
    ) -> ActorFrame:
        """On to ``dt_s`` later (the people do not react to the robot)."""
        base, period, steps = self._clock
        if dt_s != period:  # a new period: count on from here
            base, period, steps = base + steps * period, dt_s, 0
        self._clock = (base, period, steps + 1)
        # ``steps * dt_s``, as the closed loop counts its time, not a running sum.
        self._frame = self._at(base + (steps + 1) * period)
        return self._frame

    def _at(self, t: float) -> ActorFrame:
        pos, vel = sample_tracks(
            self._key, self._t_s, self._xy, self._first, self._last, self._t0, self._stride, t
        )
        return ActorFrame(pos, vel, self._radius.copy(), np.zeros((0, 5)))


def _check_inside(
    world: World, xy: NDArray[np.float64], tracks: Tracks, field: str, source: str | None
) -> None:
    x0, y0, x1, y1 = world.bounds
    out = (xy[:, 0] < x0) | (xy[:, 0] > x1) | (xy[:, 1] < y0) | (xy[:, 1] > y1)
    if out.any():
        k = int(np.flatnonzero(out)[0])
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        raise InputError(
            f"{int(out.sum())} rows of {tracks.source} fall outside the world's bounds "
            f"{tuple(world.bounds)} (person {int(tracks.ids[k])} at ({xy[k, 0]:.2f}, "
            f"{xy[k, 1]:.2f}); the placed tracks span x {lo[0]:.2f}..{hi[0]:.2f}, "
            f"y {lo[1]:.2f}..{hi[1]:.2f})",
            source=source,
            field=field,
            hint="move the tracks with offset_m and yaw_rad, or use a larger world",
        )
