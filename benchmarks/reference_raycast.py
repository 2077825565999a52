"""Today's exact ray caster (before issue 18), kept here as the baseline of the benchmarks.

``today_kernel`` is ``worlds.raycast``'s kernel as it was: one ray at a time, each step
waiting for the clearance it reads. It returns the same ranges as the library's kernel
(which marches four rays side by side) bit for bit. Not library code.
"""

import math

import numba
import numpy as np

from worlds.grid import OCCUPIED_MARK
from worlds.raycast import BOUNDARY_NUDGE_CELLS, JUMP_MIN_CELLS, SAFE_MARGIN_CELLS


@numba.njit(parallel=True, cache=True)
def today_kernel(clearance, px, py, cos_yaw, sin_yaw, cos_beam, sin_beam, t_max):
    """Ranges in cells for every (pose, beam); ``inf`` for no hit within ``t_max``.

    ``clearance`` is :attr:`OccupancyGrid.ray_clearance`;
    poses are in the grid frame in cell units, given by position and heading cos / sin.
    """
    n_poses = px.shape[0]
    n_beams = cos_beam.shape[0]
    h, w = clearance.shape
    out = np.empty((n_poses, n_beams))
    for i in numba.prange(n_poses):
        x0 = px[i]
        y0 = py[i]
        for j in range(n_beams):
            dx = cos_yaw[i] * cos_beam[j] - sin_yaw[i] * sin_beam[j]
            dy = sin_yaw[i] * cos_beam[j] + cos_yaw[i] * sin_beam[j]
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
            out[i, j] = hit if hit <= t_max else np.inf
    return out
