"""Exact distances between points, line segments and oriented boxes.

Pure numpy over ``(K, 5)`` box rows ``[x, y, yaw, length, width]`` (m, rad), ``(S, 2, 2)``
segments and ``(M, 2)`` points, all in the world frame; what the world generators place
clutter and measure clearance with.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.se2 import transform_points

_UNIT_SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


def box_distance(boxes: ArrayLike, points_xy: ArrayLike) -> NDArray[np.float64]:
    """Euclidean distance from points to oriented boxes (zero inside a box).

    Args:
        boxes: ``(K, 5)`` rows ``[x, y, yaw, length, width]`` (m, rad).
        points_xy: ``(M, 2)`` world points (m).

    Returns:
        ``(K, M)`` distances (m).
    """
    b = np.asarray(boxes, dtype=float).reshape(-1, 5)
    p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    dx = p[None, :, 0] - b[:, None, 0]
    dy = p[None, :, 1] - b[:, None, 1]
    c, s = np.cos(b[:, 2])[:, None], np.sin(b[:, 2])[:, None]
    du = np.maximum(np.abs(c * dx + s * dy) - b[:, None, 3] / 2.0, 0.0)
    dv = np.maximum(np.abs(-s * dx + c * dy) - b[:, None, 4] / 2.0, 0.0)
    return np.hypot(du, dv)


def segment_distance(segments: ArrayLike, points_xy: ArrayLike) -> NDArray[np.float64]:
    """Euclidean distance from points to line segments.

    Args:
        segments: ``(S, 2, 2)`` end points ``[[x0, y0], [x1, y1]]`` (m).
        points_xy: ``(M, 2)`` world points (m).

    Returns:
        ``(S, M)`` distances (m).
    """
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    ax, ay = seg[:, 0, 0, None], seg[:, 0, 1, None]
    abx, aby = seg[:, 1, 0, None] - ax, seg[:, 1, 1, None] - ay
    apx, apy = p[None, :, 0] - ax, p[None, :, 1] - ay
    length_sq = abx * abx + aby * aby
    t = np.clip((apx * abx + apy * aby) / np.where(length_sq > 0.0, length_sq, 1.0), 0.0, 1.0)
    return np.hypot(apx - t * abx, apy - t * aby)


def segment_box_distance(segments: ArrayLike, boxes: ArrayLike) -> NDArray[np.float64]:
    """Exact distance between line segments and oriented boxes (zero where they meet).

    Disjoint convex sets are closest at a vertex of one of them, so the distance is the
    smallest of end point-to-box and corner-to-segment distances, unless the segment
    enters the box (a Liang-Barsky clip in the box frame), when it is zero.

    Args:
        segments: ``(S, 2, 2)`` end points (m).
        boxes: ``(K, 5)`` rows ``[x, y, yaw, length, width]`` (m, rad).

    Returns:
        ``(S, K)`` distances (m).
    """
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    b = np.asarray(boxes, dtype=float).reshape(-1, 5)
    ends = box_distance(b, seg.reshape(-1, 2)).reshape(len(b), len(seg), 2).min(axis=2).T
    half = np.stack([b[:, 3], b[:, 4]], axis=-1)[:, None, :] / 2.0
    corners = transform_points(b[:, :3], half * _UNIT_SQUARE)  # (K, 4, 2)
    to_corners = segment_distance(seg, corners.reshape(-1, 2)).reshape(len(seg), len(b), 4)
    dist = np.minimum(ends, to_corners.min(axis=2))
    # Segment end points and direction in each box's frame, (S, K).
    c, s = np.cos(b[:, 2])[None, :], np.sin(b[:, 2])[None, :]
    dx0 = seg[:, 0, 0, None] - b[None, :, 0]
    dy0 = seg[:, 0, 1, None] - b[None, :, 1]
    ddx = (seg[:, 1, 0] - seg[:, 0, 0])[:, None]
    ddy = (seg[:, 1, 1] - seg[:, 0, 1])[:, None]
    t_in, t_out = np.zeros(dist.shape), np.ones(dist.shape)
    for start, step, half in (
        (c * dx0 + s * dy0, c * ddx + s * ddy, b[None, :, 3] / 2.0),
        (-s * dx0 + c * dy0, -s * ddx + c * ddy, b[None, :, 4] / 2.0),
    ):
        moving = step != 0.0
        safe = np.where(moving, step, 1.0)
        t1, t2 = (-half - start) / safe, (half - start) / safe
        t_in = np.where(moving, np.maximum(t_in, np.minimum(t1, t2)), t_in)
        t_out = np.where(moving, np.minimum(t_out, np.maximum(t1, t2)), t_out)
        # A segment parallel to this axis stays outside if it starts outside.
        t_out = np.where(~moving & (np.abs(start) > half), -1.0, t_out)
    return np.where(t_in <= t_out, 0.0, dist)
