"""Exact geometry of the actors' shapes: rays against discs and boxes, nearest box points.

The grid lidar sees actors by casting its beams analytically against people's discs and
forklifts' boxes (:func:`cast_shapes`) and keeping the nearer of that and the static hit;
the crowd pushes people away from forklifts with :func:`box_nearest`. Compiled with numba:
a loop over beams and shapes, ``B x (P + F)`` ray-shape tests without the pair arrays of
the numpy version they replaced, with which they agree to rounding
(``tests/sim/test_actor_geometry.py`` against ``tests/actor_reference.py``). A disc whose
centre is NaN (a replayed person who is absent) is never hit.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

# Below this (m) a ray is parallel to a box side (no slab crossing to compute).
_PARALLEL = 1e-12


@numba.njit(cache=True)
def _cast_disc(ox, oy, dx, dy, cx, cy, r):
    """Distance along the unit ray ``(dx, dy)`` from ``(ox, oy)`` to the disc at ``(cx, cy)``
    of radius ``r``; ``inf`` for a miss, 0 from inside."""
    rx, ry = cx - ox, cy - oy
    along = dx * rx + dy * ry  # the centre's projection on the ray
    rel_sq = rx * rx + ry * ry
    half_chord_sq = r * r - (rel_sq - along * along)
    if not half_chord_sq >= 0.0:  # a miss (or a NaN centre)
        return math.inf
    if rel_sq <= r * r:
        return 0.0
    t = along - math.sqrt(half_chord_sq)
    return t if t >= 0.0 else math.inf


@numba.njit(cache=True)
def _cast_box(ox, oy, dx, dy, box):
    """Distance along the unit ray ``(dx, dy)`` from ``(ox, oy)`` to the box ``[x, y, yaw,
    length, width]`` (slab method in its frame); ``inf`` for a miss, 0 from inside."""
    c, s = math.cos(box[2]), math.sin(box[2])
    rx, ry = ox - box[0], oy - box[1]
    t_in, t_out = 0.0, math.inf
    for start, step, half in (
        (c * rx + s * ry, dx * c + dy * s, box[3] / 2),
        (-s * rx + c * ry, -(dx * s) + dy * c, box[4] / 2),
    ):
        if abs(step) > _PARALLEL:
            t1, t2 = (-half - start) / step, (half - start) / step
            t_in = max(t_in, min(t1, t2))
            t_out = min(t_out, max(t1, t2))
        elif abs(start) > half:  # parallel to this axis, outside its two sides
            t_out = -1.0
    return t_in if t_in <= t_out else math.inf


@numba.njit(cache=True)
def cast_shapes(pose, angles_rad, centres, radii, boxes, max_range_m):
    """``(B,)`` ranges (m) of beams at ``angles_rad`` (sensor frame) from a world ``pose``
    ``(x, y, yaw)`` to the nearest of ``(P, 2)`` discs of ``(P,)`` radii and ``(F, 5)`` boxes
    ``[x, y, yaw, length, width]``; ``inf`` where none lies within ``max_range_m``.

    Shapes wholly beyond the range (their nearest point, or their bounding circle's, farther
    than ``max_range_m``) are left out first: none of their hits could count.
    """
    ox, oy = pose[0], pose[1]
    near_discs = [
        p
        for p in range(len(centres))
        if math.hypot(centres[p, 0] - ox, centres[p, 1] - oy) - radii[p] <= max_range_m
    ]
    near_boxes = [
        f
        for f in range(len(boxes))
        if math.hypot(boxes[f, 0] - ox, boxes[f, 1] - oy) - math.hypot(boxes[f, 3], boxes[f, 4]) / 2
        <= max_range_m
    ]
    out = np.empty(len(angles_rad))
    for k in range(len(angles_rad)):
        heading = pose[2] + angles_rad[k]
        dx, dy = math.cos(heading), math.sin(heading)
        t = math.inf
        for p in near_discs:
            t = min(t, _cast_disc(ox, oy, dx, dy, centres[p, 0], centres[p, 1], radii[p]))
        for f in near_boxes:
            t = min(t, _cast_box(ox, oy, dx, dy, boxes[f]))
        out[k] = t if t <= max_range_m else math.inf
    return out


@numba.njit(cache=True)
def discs_approach(start, centres, radius_m, others, others_radius_m):
    """Whether a disc of radius ``radius_m`` moving from ``(2,)`` ``start`` through ``(M, 2)``
    centres overlaps one of ``(P, 2)`` others of ``(P,)`` radii at a centre nearer to it
    than ``start`` is (touching is free; a NaN centre overlaps nothing): a disc already
    overlapping another may move away from it, not further in."""
    for p in range(len(others)):
        reach = radius_m + others_radius_m[p]
        was = math.hypot(start[0] - others[p, 0], start[1] - others[p, 1])
        for m in range(len(centres)):
            gap = math.hypot(centres[m, 0] - others[p, 0], centres[m, 1] - others[p, 1])
            if gap < reach and gap < was:
                return True
    return False


@numba.njit(cache=True)
def box_nearest(points, boxes):
    """Distance from ``(P, 2)`` points to ``(F, 5)`` boxes and the unit vectors from each
    box's nearest point to the point: ``(P, F)`` and ``(P, F, 2)`` (zero vectors inside)."""
    dist = np.empty((len(points), len(boxes)))
    away = np.zeros((len(points), len(boxes), 2))
    for f in range(len(boxes)):
        c, s = math.cos(boxes[f, 2]), math.sin(boxes[f, 2])
        hl, hw = boxes[f, 3] / 2, boxes[f, 4] / 2
        for p in range(len(points)):
            dx, dy = points[p, 0] - boxes[f, 0], points[p, 1] - boxes[f, 1]
            u, v = c * dx + s * dy, -s * dx + c * dy
            du, dv = u - min(max(u, -hl), hl), v - min(max(v, -hw), hw)
            d = math.hypot(du, dv)
            dist[p, f] = d
            if d > 0.0:
                away[p, f, 0] = (c * du - s * dv) * (1.0 / d)
                away[p, f, 1] = (s * du + c * dv) * (1.0 / d)
    return dist, away


def discs_overlap_box(
    centres: NDArray[np.float64], radii: NDArray[np.float64], boxes: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """``(P,)`` whether each disc overlaps any of ``(F, 5)`` boxes (touching is free)."""
    if len(boxes) == 0 or len(centres) == 0:
        return np.zeros(len(centres), dtype=bool)
    dist, _ = box_nearest(centres, boxes)
    return (dist < radii[:, None]).any(axis=1)
