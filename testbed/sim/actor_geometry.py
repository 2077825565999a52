"""Exact geometry of the actors' shapes: rays against discs and boxes, nearest box points.

The grid lidar sees actors by casting its beams analytically against people's discs and
forklifts' boxes (:func:`cast_shapes`) and keeping the nearer of that and the static hit;
the crowd pushes people away from forklifts with :func:`box_nearest`. Pure numpy, all
beams and all shapes at once: ``(B, P)`` and ``(B, F)`` arrays, a few hundred kilobytes
for a 360-beam scan among a hundred people.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

# Below this (m) a ray is parallel to a box side (no slab crossing to compute).
_PARALLEL = 1e-12


def cast_discs(
    origin: NDArray[np.float64],
    dirs: NDArray[np.float64],
    centres: NDArray[np.float64],
    radii: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``(B,)`` distance (m) along ``(B, 2)`` unit rays from ``(2,)`` ``origin`` to the first of
    ``(P, 2)`` discs of ``(P,)`` radii; ``inf`` for a miss. A ray starting inside a disc hits
    it at 0."""
    if len(centres) == 0:
        return np.full(len(dirs), np.inf)
    rel = centres - origin  # (P, 2)
    along = dirs @ rel.T  # (B, P): projection of each centre on each ray
    closest_sq = np.einsum("pk,pk->p", rel, rel)[None, :] - along**2
    half_chord_sq = radii[None, :] ** 2 - closest_sq
    hit = half_chord_sq >= 0.0
    half = np.sqrt(np.where(hit, half_chord_sq, 0.0))
    near = along - half
    inside = np.einsum("pk,pk->p", rel, rel) <= radii**2
    t = np.where(inside[None, :], 0.0, near)
    t = np.where(hit & ((t >= 0.0) | inside[None, :]), t, np.inf)
    return t.min(axis=1)


def cast_boxes(
    origin: NDArray[np.float64], dirs: NDArray[np.float64], boxes: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``(B,)`` distance (m) along ``(B, 2)`` unit rays from ``(2,)`` ``origin`` to the first of
    ``(F, 5)`` boxes ``[x, y, yaw, length, width]`` (slab method in each box's frame); ``inf``
    for a miss, 0 from inside a box."""
    if len(boxes) == 0:
        return np.full(len(dirs), np.inf)
    c, s = np.cos(boxes[:, 2]), np.sin(boxes[:, 2])
    dx, dy = origin[0] - boxes[:, 0], origin[1] - boxes[:, 1]
    t_in = np.zeros((len(dirs), len(boxes)))
    t_out = np.full((len(dirs), len(boxes)), np.inf)
    for start, step, half in (
        (c * dx + s * dy, np.outer(dirs[:, 0], c) + np.outer(dirs[:, 1], s), boxes[:, 3] / 2),
        (-s * dx + c * dy, -np.outer(dirs[:, 0], s) + np.outer(dirs[:, 1], c), boxes[:, 4] / 2),
    ):
        moving = np.abs(step) > _PARALLEL
        safe = np.where(moving, step, 1.0)
        t1, t2 = (-half - start) / safe, (half - start) / safe
        t_in = np.where(moving, np.maximum(t_in, np.minimum(t1, t2)), t_in)
        t_out = np.where(moving, np.minimum(t_out, np.maximum(t1, t2)), t_out)
        # A ray parallel to this axis misses unless it runs between the two sides.
        t_out = np.where(~moving & (np.abs(start) > half)[None, :], -1.0, t_out)
    return np.where(t_in <= t_out, t_in, np.inf).min(axis=1)


def cast_shapes(
    pose: tuple[float, float, float],
    angles_rad: NDArray[np.float64],
    centres: NDArray[np.float64],
    radii: NDArray[np.float64],
    boxes: NDArray[np.float64],
    max_range_m: float,
) -> NDArray[np.float64]:
    """``(B,)`` ranges (m) of beams at ``angles_rad`` (sensor frame) from a world ``pose`` to
    the nearest disc or box; ``inf`` where none lies within ``max_range_m``."""
    heading = pose[2] + angles_rad
    dirs = np.column_stack([np.cos(heading), np.sin(heading)])
    origin = np.array(pose[:2])
    t = np.minimum(cast_discs(origin, dirs, centres, radii), cast_boxes(origin, dirs, boxes))
    return np.where(t <= max_range_m, t, np.inf)


def box_nearest(
    points: NDArray[np.float64], boxes: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Distance from ``(P, 2)`` points to ``(F, 5)`` boxes and the unit vectors from each
    box's nearest point to the point: ``(P, F)`` and ``(P, F, 2)`` (zero vectors inside)."""
    c, s = np.cos(boxes[:, 2]), np.sin(boxes[:, 2])
    dx = points[:, None, 0] - boxes[None, :, 0]
    dy = points[:, None, 1] - boxes[None, :, 1]
    u, v = c * dx + s * dy, -s * dx + c * dy
    du = u - np.clip(u, -boxes[:, 3] / 2, boxes[:, 3] / 2)
    dv = v - np.clip(v, -boxes[:, 4] / 2, boxes[:, 4] / 2)
    dist = np.hypot(du, dv)
    scale = np.where(dist > 0.0, 1.0 / np.where(dist > 0.0, dist, 1.0), 0.0)
    away = np.stack([(c * du - s * dv) * scale, (s * du + c * dv) * scale], axis=-1)
    return dist, away


def discs_overlap_box(
    centres: NDArray[np.float64], radii: NDArray[np.float64], boxes: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """``(P,)`` whether each disc overlaps any of ``(F, 5)`` boxes (touching is free)."""
    if len(boxes) == 0 or len(centres) == 0:
        return np.zeros(len(centres), dtype=bool)
    dist, _ = box_nearest(centres, boxes)
    return (dist < radii[:, None]).any(axis=1)
