"""Ray casting against an occupancy grid: the fast path for expected scans.

Each ray marches through the grid frame in cell units. Far from walls it jumps ahead
by a distance the Euclidean distance field proves empty (sphere tracing); near walls it
steps exactly from cell boundary to cell boundary (a DDA). The range returned is the
distance to the boundary of the first occupied cell the ray enters, which is exact for
the rasterised map. The kernel is compiled with numba and runs in parallel over poses;
within a pose four rays march side by side (a step mostly waits for the clearance it
reads, so independent rays overlap their reads), each taking exactly its own steps, and
a batch of poses is cast block by block of the map rather than in the caller's order, so
that consecutive scans find the grid they read in cache. Neither changes a range.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError
from worlds.grid import OCCUPIED_MARK, OccupancyGrid
from worlds.lidar import LidarSpec
from worlds.se2 import as_poses, wrap_angle, wrap_float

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
# Side, in cells, of the blocks a batch of poses is cast in order of (see _locality_order).
LOCALITY_BLOCK_CELLS = 32


# States of a ray in :func:`_march_step`.
_MARCHING, _HIT, _MISS = 0, 1, 2


@numba.njit(inline="always")
def _march_step(clearance, x0, y0, dx, dy, t, t_max):
    """One step of a ray from ``(x0, y0)`` along unit ``(dx, dy)`` at ``t`` (grid frame,
    cell units): ``(t, state)``, the next ``t`` while marching, the hit's ``t``, or a miss
    (past ``t_max`` or out of the grid).

    Written to branch little: a step's cost is mostly the latency of its clearance read,
    and a mispredicted branch throws away the work the other rays had in flight. The cell
    index floors (equal to truncation wherever the ray is in the grid, and -1 left of or
    below it, so one unsigned comparison per axis catches every way out), and the jump and
    the boundary step are both computed and one is picked, without a branch between them.
    """
    if not t <= t_max:
        return t, _MISS
    h, w = clearance.shape
    x = x0 + t * dx
    y = y0 + t * dy
    # The cell the ray is about to cross: on a boundary, the one it enters, so that the
    # step to the next boundary is never zero (a zero step and a nudge too small to move
    # x or y would stall the march).
    ix = math.floor(x) if dx >= 0.0 else math.ceil(x) - 1
    iy = math.floor(y) if dy >= 0.0 else math.ceil(y) - 1
    if numba.uint64(ix) >= numba.uint64(w) or numba.uint64(iy) >= numba.uint64(h):
        return t, _MISS
    c = clearance[iy, ix]
    if c == OCCUPIED_MARK:
        return t, _HIT
    free_cells = c - SAFE_MARGIN_CELLS
    tx = ((ix + 1.0 - x) / dx if dx > 0.0 else (ix - x) / dx) if dx != 0.0 else np.inf
    ty = ((iy + 1.0 - y) / dy if dy > 0.0 else (iy - y) / dy) if dy != 0.0 else np.inf
    to_boundary = min(tx, ty) + BOUNDARY_NUDGE_CELLS
    return t + (free_cells if free_cells >= JUMP_MIN_CELLS else to_boundary), _MARCHING


@numba.njit(inline="always")
def _next_ray(nxt, n, cy, sy, cos_beam, sin_beam):
    """Beam ``nxt`` of a pose with heading cos / sin ``cy``, ``sy``: ``(index, dx, dy, t,
    nxt + 1)``; index -1 when all ``n`` beams are taken."""
    if nxt >= n:
        return -1, 0.0, 0.0, 0.0, nxt
    dx = cy * cos_beam[nxt] - sy * sin_beam[nxt]
    dy = sy * cos_beam[nxt] + cy * sin_beam[nxt]
    return nxt, dx, dy, 0.0, nxt + 1


@numba.njit(inline="always")
def _cast_pose_inline(clearance, x0, y0, cy, sy, cos_beam, sin_beam, t_max, out):
    """Every beam of one pose into ``out`` (cells; ``inf`` for no hit within ``t_max``).

    Four rays march side by side, each lane taking the next beam when its ray ends: a
    step's cost is mostly waiting for the clearance it reads, and four independent rays
    keep four reads in flight. Each ray takes exactly the steps it would alone.
    """
    n = cos_beam.shape[0]
    nxt = 0
    j0, dx0, dy0, t0, nxt = _next_ray(nxt, n, cy, sy, cos_beam, sin_beam)
    j1, dx1, dy1, t1, nxt = _next_ray(nxt, n, cy, sy, cos_beam, sin_beam)
    j2, dx2, dy2, t2, nxt = _next_ray(nxt, n, cy, sy, cos_beam, sin_beam)
    j3, dx3, dy3, t3, nxt = _next_ray(nxt, n, cy, sy, cos_beam, sin_beam)
    active = (j0 >= 0) + (j1 >= 0) + (j2 >= 0) + (j3 >= 0)
    while active > 0:
        if j0 >= 0:
            t0, state = _march_step(clearance, x0, y0, dx0, dy0, t0, t_max)
            if state != _MARCHING:
                out[j0] = t0 if state == _HIT else np.inf
                j0, dx0, dy0, t0, nxt = _next_ray(nxt, n, cy, sy, cos_beam, sin_beam)
                active -= j0 < 0
        if j1 >= 0:
            t1, state = _march_step(clearance, x0, y0, dx1, dy1, t1, t_max)
            if state != _MARCHING:
                out[j1] = t1 if state == _HIT else np.inf
                j1, dx1, dy1, t1, nxt = _next_ray(nxt, n, cy, sy, cos_beam, sin_beam)
                active -= j1 < 0
        if j2 >= 0:
            t2, state = _march_step(clearance, x0, y0, dx2, dy2, t2, t_max)
            if state != _MARCHING:
                out[j2] = t2 if state == _HIT else np.inf
                j2, dx2, dy2, t2, nxt = _next_ray(nxt, n, cy, sy, cos_beam, sin_beam)
                active -= j2 < 0
        if j3 >= 0:
            t3, state = _march_step(clearance, x0, y0, dx3, dy3, t3, t_max)
            if state != _MARCHING:
                out[j3] = t3 if state == _HIT else np.inf
                j3, dx3, dy3, t3, nxt = _next_ray(nxt, n, cy, sy, cos_beam, sin_beam)
                active -= j3 < 0


@numba.njit(cache=True)
def _cast_pose(clearance, x0, y0, cy, sy, cos_beam, sin_beam, t_max, out):
    """:func:`_cast_pose_inline`, callable on its own (one scan)."""
    _cast_pose_inline(clearance, x0, y0, cy, sy, cos_beam, sin_beam, t_max, out)


@numba.njit(parallel=True, cache=True)
def _cast_kernel(clearance, px, py, cos_yaw, sin_yaw, cos_beam, sin_beam, t_max, order):
    """Ranges in cells for every (pose, beam); ``inf`` for no hit within ``t_max``.

    ``clearance`` is :attr:`OccupancyGrid.ray_clearance`;
    poses are in the grid frame in cell units, given by position and heading cos / sin,
    and cast in the sequence ``order`` (:func:`_locality_order`). Runs in parallel over
    poses.
    """
    out = np.empty((px.shape[0], cos_beam.shape[0]))
    for k in numba.prange(px.shape[0]):
        i = order[k]
        _cast_pose_inline(
            clearance, px[i], py[i], cos_yaw[i], sin_yaw[i], cos_beam, sin_beam, t_max, out[i]
        )
    return out


@numba.njit(cache=True)
def _cast_kernel_serial(clearance, px, py, cos_yaw, sin_yaw, cos_beam, sin_beam, t_max, order):
    """:func:`_cast_kernel` on the calling thread (a scan or two: no thread start-up)."""
    out = np.empty((px.shape[0], cos_beam.shape[0]))
    for k in range(px.shape[0]):
        i = order[k]
        _cast_pose_inline(
            clearance, px[i], py[i], cos_yaw[i], sin_yaw[i], cos_beam, sin_beam, t_max, out[i]
        )
    return out


def _locality_order(x_cells: NDArray[np.float64], y_cells: NDArray[np.float64]) -> NDArray:
    """The sequence to cast poses in: by blocks of ``LOCALITY_BLOCK_CELLS`` cells, row by
    row, so that consecutive scans read the same part of the grid from cache (random
    poses over a large map otherwise miss it on most steps). Each pose's ranges are the
    same in any sequence."""
    if x_cells.size <= 1:
        return np.zeros(x_cells.size, dtype=np.intp)
    return np.lexsort((x_cells // LOCALITY_BLOCK_CELLS, y_cells // LOCALITY_BLOCK_CELLS))


class RayCaster:
    """:func:`raycast` for one grid and one lidar, its per-call set-up done once.

    What a simulator's grid lidar calls every scan: the beams' cos and sin are computed
    here, and a grid whose origin is not rotated (every rasterised world) moves poses
    into its frame by a subtraction, which gives the same numbers as the general
    transform. Ranges are those of :func:`raycast` bit for bit.

    Args:
        grid: The map (its ray clearance is built here if it is not yet).
        spec: The lidar; its ``max_range_m`` and beam angles are used.
        angles_rad: ``(B,)`` beam angles in the sensor frame, overriding ``spec.angles()``.
    """

    def __init__(
        self, grid: OccupancyGrid, spec: LidarSpec, angles_rad: ArrayLike | None = None
    ) -> None:
        angles = spec.angles() if angles_rad is None else np.asarray(angles_rad, dtype=float)
        self.grid = grid
        self._clearance = grid.ray_clearance
        self._cos_beam = np.cos(angles.reshape(-1))
        self._sin_beam = np.sin(angles.reshape(-1))
        self._t_max = spec.max_range_m / grid.resolution_m
        # Composing with the inverse of an unrotated origin (yaw 0, so cos 1 and sin -0)
        # is x - x0, y - y0 and the wrapped yaw, exactly.
        self._shift = grid.origin[:2].copy() if grid.origin[2] == 0.0 else None

    def cast(self, poses: ArrayLike) -> NDArray[np.float64]:
        """Ranges of :func:`raycast` for ``(N, 3)`` or ``(3,)`` world poses."""
        try:
            p = as_poses(poses)
        except ValueError as exc:
            raise InputError(str(exc), field="poses") from None
        single = p.ndim == 1
        q = p.reshape(-1, 3)
        res = self.grid.resolution_m
        if self._shift is not None:
            x, y, yaw = q[:, 0] - self._shift[0], q[:, 1] - self._shift[1], wrap_angle(q[:, 2])
        else:
            p_grid = self.grid.poses_to_grid_frame(q)
            x, y, yaw = p_grid[:, 0], p_grid[:, 1], p_grid[:, 2]
        serial = len(q) * self._cos_beam.size <= SERIAL_MAX_RAYS
        kernel = _cast_kernel_serial if serial else _cast_kernel
        x_cells, y_cells = x / res, y / res
        ranges = kernel(
            self._clearance,
            x_cells,
            y_cells,
            np.cos(yaw),
            np.sin(yaw),
            self._cos_beam,
            self._sin_beam,
            self._t_max,
            _locality_order(x_cells, y_cells),
        )
        ranges *= res
        return ranges[0] if single else ranges

    def cast_one(self, x: float, y: float, yaw: float) -> NDArray[np.float64]:
        """:meth:`cast` of one finite world pose given as floats (a simulator's scan), ``(B,)``
        ranges, without the array set-up of a batch: the same numbers."""
        if self._shift is None:
            return self.cast(np.array([x, y, yaw]))
        res = self.grid.resolution_m
        yaw = wrap_float(yaw)
        out = np.empty(self._cos_beam.size)
        _cast_pose(
            self._clearance,
            (x - self._shift[0]) / res,
            (y - self._shift[1]) / res,
            math.cos(yaw),
            math.sin(yaw),
            self._cos_beam,
            self._sin_beam,
            self._t_max,
            out,
        )
        out *= res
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
    return RayCaster(grid, spec, angles_rad).cast(poses)
