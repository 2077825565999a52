"""Motion samples from tracks: each track cut into short timed pieces with their velocity.

A track's consecutive rows ``(t_i, p_i) -> (t_{i+1}, p_{i+1})`` are one *segment* moving at
``(p_{i+1} - p_i) / (t_{i+1} - t_i)``. Each segment is split into pieces no longer than
``max_step_m`` (so a 1.3 m/s walker sampled at 2.5 Hz leaves a sample in every cell it
crosses) and each piece becomes one sample at its midpoint, carrying its duration: summed
over a cell, durations give person-seconds there. Segments across a gap longer than
``max_gap_s`` (a lost track) are left out. All arrays, no loop over rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError


@dataclass(frozen=True, eq=False)
class MotionSamples:
    """Timed motion samples, ordered by person, then time.

    Args:
        xy_m: ``(S, 2)`` sample positions (m), the midpoints of the pieces.
        t_s: ``(S,)`` time at the midpoint (s).
        heading_rad: ``(S,)`` direction of motion in ``(-pi, pi]`` (0 for a standstill).
        speed_mps: ``(S,)`` speed (m/s).
        dt_s: ``(S,)`` duration each sample stands for (s).
        track: ``(S,)`` int64 index of the track (person) it came from.
        span_s: ``(2,)`` first and last time of the input rows (s).
    """

    xy_m: NDArray[np.float64]
    t_s: NDArray[np.float64]
    heading_rad: NDArray[np.float64]
    speed_mps: NDArray[np.float64]
    dt_s: NDArray[np.float64]
    track: NDArray[np.int64]
    span_s: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.t_s.size)


def motion_samples(
    t_s: ArrayLike,
    ids: ArrayLike,
    xy_m: ArrayLike,
    max_step_m: float,
    max_gap_s: float,
) -> MotionSamples:
    """Split tracks into timed motion samples.

    Args:
        t_s: ``(N,)`` times (s).
        ids: ``(N,)`` person ids.
        xy_m: ``(N, 2)`` positions (m).
        max_step_m: Longest piece (m), e.g. a quarter of the map's cell.
        max_gap_s: Consecutive rows further apart in time are not joined (s).

    Raises:
        InputError: Inconsistent shapes, or non-positive ``max_step_m`` / ``max_gap_s``.
    """
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    person = np.asarray(ids).reshape(-1)
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    if not (t.size == person.size == xy.shape[0]):
        raise InputError(
            f"{t.size} times, {person.size} ids and {xy.shape[0]} positions", field="tracks"
        )
    for name, value in (("max_step_m", max_step_m), ("max_gap_s", max_gap_s)):
        if not (np.isfinite(value) and value > 0.0):
            raise InputError(f"must be a positive number, got {value!r}", field=name)
    order = np.lexsort((t, person))
    t, person, xy = t[order], person[order], xy[order]
    span = np.array([t.min(), t.max()]) if t.size else np.zeros(2)
    _, track = np.unique(person, return_inverse=True)
    dt = np.diff(t)
    joined = (track[1:] == track[:-1]) & (dt > 0.0) & (dt <= max_gap_s)
    first = np.flatnonzero(joined)
    delta = xy[first + 1] - xy[first]
    seg_dt = dt[first]
    length = np.hypot(delta[:, 0], delta[:, 1])
    pieces = np.maximum(np.ceil(length / max_step_m), 1).astype(np.int64)
    seg = np.repeat(np.arange(first.size), pieces)
    within = np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    frac = (within + 0.5) / pieces[seg]
    velocity = delta / seg_dt[:, None]
    return MotionSamples(
        xy_m=xy[first][seg] + frac[:, None] * delta[seg],
        t_s=t[first][seg] + frac * seg_dt[seg],
        heading_rad=np.arctan2(velocity[:, 1], velocity[:, 0])[seg],
        speed_mps=(length / seg_dt)[seg],
        dt_s=(seg_dt / pieces)[seg],
        track=track[first][seg].astype(np.int64),
        span_s=span,
    )
