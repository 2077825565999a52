"""Ray casting against an occupancy grid: the fast path for expected scans.

Each ray marches through the grid frame in cell units. Far from walls it jumps ahead
by a distance the Euclidean distance field proves empty (sphere tracing); near walls it
steps exactly from cell boundary to cell boundary (a DDA). The range returned is the
distance to the boundary of the first occupied cell the ray enters, which is exact for
the rasterised map. The kernel is compiled with numba and runs in parallel over rays.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError
from worlds.grid import OCCUPIED_MARK, OccupancyGrid
from worlds.lidar import LidarSpec
from worlds.se2 import as_poses

# A point in a cell is at most sqrt(2)/2 cells from that cell's centre, and so is any point
# of an occupied cell from its own centre: a jump of (distance field - sqrt(2)) cells is safe.
SAFE_MARGIN_CELLS = np.sqrt(2.0) + 1e-6
# Below this clearance a jump gains less than a DDA step, so the kernel steps cell by cell.
JUMP_MIN_CELLS = 0.5
# Nudge past a cell boundary so that truncation lands in the next cell.
BOUNDARY_NUDGE_CELLS = 1e-9
# Up to this many rays (a few scans) are cast on the calling thread: starting the thread
# pool would cost more than the casting. Either way the ranges are the same.
SERIAL_MAX_RAYS = 4096


@numba.njit(inline="always")
def _cast_ray(clearance, x0, y0, dx, dy, t_max):
    """Range in cells of one ray from ``(x0, y0)`` along unit ``(dx, dy)``, grid frame in
    cell units; ``inf`` for no hit within ``t_max``."""
    h, w = clearance.shape
    t = 0.0
    hit = np.inf
    while t <= t_max:
        x = x0 + t * dx
        y = y0 + t * dy
        if x < 0.0 or y < 0.0:
            break
        # The cell the ray is about to cross: on a boundary, the one it enters, so
        # that the step to the next boundary is never zero (a zero step and a nudge
        # too small to move x or y would stall the march).
        ix = int(x) if dx >= 0.0 else math.ceil(x) - 1
        iy = int(y) if dy >= 0.0 else math.ceil(y) - 1
        if ix < 0 or iy < 0 or ix >= w or iy >= h:
            break
        c = clearance[iy, ix]
        if c == OCCUPIED_MARK:
            hit = t
            break
        free_cells = c - SAFE_MARGIN_CELLS
        if free_cells >= JUMP_MIN_CELLS:
            t += free_cells
            continue
        tx = ((ix + 1.0 - x) / dx if dx > 0.0 else (ix - x) / dx) if dx != 0.0 else np.inf
        ty = ((iy + 1.0 - y) / dy if dy > 0.0 else (iy - y) / dy) if dy != 0.0 else np.inf
        t += min(tx, ty) + BOUNDARY_NUDGE_CELLS
    return hit if hit <= t_max else np.inf


@numba.njit(parallel=True, cache=True)
def _cast_kernel(clearance, px, py, cos_yaw, sin_yaw, cos_beam, sin_beam, t_max):
    """Ranges in cells for every (pose, beam); ``inf`` for no hit within ``t_max``.

    ``clearance`` is :attr:`OccupancyGrid.ray_clearance`;
    poses are in the grid frame in cell units, given by position and heading cos / sin.
    Runs in parallel over poses.
    """
    n_poses = px.shape[0]
    n_beams = cos_beam.shape[0]
    out = np.empty((n_poses, n_beams))
    for i in numba.prange(n_poses):
        for j in range(n_beams):
            dx = cos_yaw[i] * cos_beam[j] - sin_yaw[i] * sin_beam[j]
            dy = sin_yaw[i] * cos_beam[j] + cos_yaw[i] * sin_beam[j]
            out[i, j] = _cast_ray(clearance, px[i], py[i], dx, dy, t_max)
    return out


@numba.njit(cache=True)
def _cast_kernel_serial(clearance, px, py, cos_yaw, sin_yaw, cos_beam, sin_beam, t_max):
    """:func:`_cast_kernel` on the calling thread (a scan or two: no thread start-up)."""
    n_poses = px.shape[0]
    n_beams = cos_beam.shape[0]
    out = np.empty((n_poses, n_beams))
    for i in range(n_poses):
        for j in range(n_beams):
            dx = cos_yaw[i] * cos_beam[j] - sin_yaw[i] * sin_beam[j]
            dy = sin_yaw[i] * cos_beam[j] + cos_yaw[i] * sin_beam[j]
            out[i, j] = _cast_ray(clearance, px[i], py[i], dx, dy, t_max)
    return out


def raycast(
    grid: OccupancyGrid,
    poses: ArrayLike,
    spec: LidarSpec,
    angles_rad: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Exact (noise-free) lidar ranges for many poses against an occupancy grid.

    Args:
        grid: The map. Only OCCUPIED cells stop a ray; a ray that leaves the grid or
            reaches ``spec.max_range_m`` returns no hit.
        poses: ``(N, 3)`` or ``(3,)`` sensor poses in the world frame.
        spec: The lidar; its ``max_range_m`` and beam angles are used.
        angles_rad: ``(B,)`` beam angles in the sensor frame, overriding ``spec.angles()``.

    Returns:
        ``(N, B)`` ranges in metres (``(B,)`` for a single pose); ``inf`` for no hit and
        0 for a sensor inside an occupied cell.
    """
    try:
        p = as_poses(poses)
    except ValueError as exc:
        raise InputError(str(exc), field="poses") from None
    single = p.ndim == 1
    p_grid = grid.poses_to_grid_frame(p.reshape(-1, 3))
    angles = spec.angles() if angles_rad is None else np.asarray(angles_rad, dtype=float)
    res = grid.resolution_m
    kernel = (
        _cast_kernel if p_grid.shape[0] * angles.size > SERIAL_MAX_RAYS else _cast_kernel_serial
    )
    ranges = kernel(
        grid.ray_clearance,
        p_grid[:, 0] / res,
        p_grid[:, 1] / res,
        np.cos(p_grid[:, 2]),
        np.sin(p_grid[:, 2]),
        np.cos(angles.reshape(-1)),
        np.sin(angles.reshape(-1)),
        spec.max_range_m / res,
    )
    ranges *= res
    return ranges[0] if single else ranges
