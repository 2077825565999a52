"""Exact clearance of the simulator's disc from its boxes, to skip Bullet where it is certain.

:class:`~testbed.sim.simulator.Simulator` asks Bullet (``getClosestPoints``) whether its disc
touches a box only where :func:`box_clearance`, the exact 2D distance from the disc's
centre to the nearest box (world frame, m), is within :data:`CLEARANCE_MARGIN_M` of the
disc's radius: farther away Bullet's answer is certain to be "no contact", so skipping it
changes nothing.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

# Bullet is asked about a disc only when the exact distance from its centre to the nearest
# box is within this of its radius (m). Bullet's disc-to-box distances are within 2 um of
# the exact ones (measured near every box of the warehouse), so a disc farther away is
# certainly clear (tests/sim/test_simulator.py checks Bullet's answers there).
CLEARANCE_MARGIN_M = 1e-3


def box_frames(boxes: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(K, 6)`` rows ``[x, y, cos yaw, sin yaw, length / 2, width / 2]`` of ``(K, 5)`` box
    rows ``[x, y, yaw, length, width]``: what :func:`box_clearance` reads."""
    b = np.asarray(boxes, dtype=float).reshape(-1, 5)
    return np.column_stack(
        [b[:, 0], b[:, 1], np.cos(b[:, 2]), np.sin(b[:, 2]), b[:, 3] / 2.0, b[:, 4] / 2.0]
    )


@numba.njit(cache=True)
def box_clearance(x: float, y: float, frames: NDArray[np.float64]) -> float:
    """Exact distance from the point ``(x, y)`` to the nearest box of :func:`box_frames` (m):
    :func:`worlds.distances.box_distance`'s formula, compiled for one point; 0 inside a box,
    ``inf`` without boxes."""
    best = math.inf
    for k in range(frames.shape[0]):
        dx, dy = x - frames[k, 0], y - frames[k, 1]
        c, s = frames[k, 2], frames[k, 3]
        du = max(abs(c * dx + s * dy) - frames[k, 4], 0.0)
        dv = max(abs(-s * dx + c * dy) - frames[k, 5], 0.0)
        best = min(best, math.hypot(du, dv))
    return best


@numba.njit(cache=True)
def box_clearances(xy: NDArray[np.float64], frames: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(M,)`` :func:`box_clearance` of ``(M, 2)`` points (m)."""
    out = np.empty(xy.shape[0])
    for m in range(xy.shape[0]):
        out[m] = box_clearance(xy[m, 0], xy[m, 1], frames)
    return out
