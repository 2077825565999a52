"""The likelihood-field sensor model (Probabilistic Robotics, table 6.3) and its kernel."""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from testbed.localisation.config import MCLConfig
from worlds.errors import InputError
from worlds.grid import OccupancyGrid

# A floor on per-cell log-likelihoods, so that z_rand = 0 with a far max_dist cannot give
# log(0) = -inf (which would make every weight nan once all particles share it).
_LOG_LIKELIHOOD_FLOOR = math.log(np.finfo(float).tiny)
# The kernel indexes the table with 32-bit integers.
_MAX_TABLE_CELLS = 2**31 - 1


def likelihood_field_table(
    grid: OccupancyGrid, config: MCLConfig, max_range_m: float
) -> tuple[NDArray[np.float64], float]:
    """Per-cell log-likelihood of a beam end point (Probabilistic Robotics, table 6.3).

    ``log(z_hit * N(d; 0, sigma_hit) + z_rand / max_range)`` with ``d`` the distance from
    the cell centre to the nearest occupied cell centre, clamped to
    ``laser_likelihood_max_dist``.

    Args:
        grid: The map; its (cached) distance field is used.
        config: ``z_hit``, ``z_rand``, ``sigma_hit``, ``laser_likelihood_max_dist``.
        max_range_m: The lidar's maximum range (m), the support of ``z_rand``.

    Returns:
        ``(H + 2, W + 2)`` table: the grid's cells in ``[1:-1, 1:-1]`` and a one-cell
        border holding the value of an end point outside the map (the clamped distance),
        so that a lookup clips its indices to ``[-1, W]`` and adds one instead of masking;
        and that outside value.
    """
    cells = (grid.shape[0] + 2) * (grid.shape[1] + 2)
    if cells > _MAX_TABLE_CELLS:
        raise InputError(
            f"a {grid.shape[1]} x {grid.shape[0]} grid is too large for the likelihood "
            f"field (at most {_MAX_TABLE_CELLS} cells)",
            field="grid.cells",
            hint="use a coarser resolution or crop the map",
        )
    sigma = config.sigma_hit
    d = np.minimum(grid.distance_field, config.laser_likelihood_max_dist)
    gauss = np.exp(-0.5 * (d / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
    table = np.log(config.z_hit * gauss + config.z_rand / max_range_m)
    d_out = config.laser_likelihood_max_dist
    gauss_out = math.exp(-0.5 * (d_out / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
    z_out = config.z_hit * gauss_out + config.z_rand / max_range_m
    outside = math.log(z_out) if z_out > 0.0 else _LOG_LIKELIHOOD_FLOOR
    padded = np.pad(np.maximum(table, _LOG_LIKELIHOOD_FLOOR), 1, constant_values=outside)
    padded.setflags(write=False)
    return padded, outside


@numba.njit(cache=True)
def scan_log_likelihoods(
    table: NDArray[np.float64],
    resolution_m: float,
    poses_grid: NDArray[np.float64],
    points_sensor: NDArray[np.float64],
    yaw_trig: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Sum over beams of the log-likelihood of each beam's end point, for every pose.

    The hot kernel: one table lookup per particle and beam. Compiled with numba, it runs
    about 6x faster than the same gather in numpy (0.2 vs 1.3 us per particle at 60
    beams, 2000 particles), which would spend its time on ``(N, B)`` temporaries. Per
    particle, a first pass finds every beam's table cell (independent beams, which the
    compiler runs several at a time in vector registers; 32-bit indices, since 64-bit
    float-to-int conversions have no vector form on AVX2) and a second sums the looked-up
    values beam by beam, in the same order as one pass would: the same sums bit for bit,
    about 1.7x faster.

    Args:
        table: ``(H + 2, W + 2)`` padded table from :func:`likelihood_field_table`.
        resolution_m: Cell side (m).
        poses_grid: ``(N, 3)`` sensor poses in the grid frame (origin at cell (0, 0)'s
            lower-left corner, axes along the grid), m, m, rad; finite.
        points_sensor: ``(B, 2)`` valid beam end points in the sensor frame (m).
        yaw_trig: ``(2, N)`` array to fill with the cos (row 0) and sin (row 1) of every
            pose's yaw, for a caller that needs them too (the filter's estimate), or None.

    Returns:
        ``(N,)`` log-likelihoods ``log p(z | x)`` (the product of beam likelihoods).
    """
    h, w = table.shape[0] - 2, table.shape[1] - 2
    row_len = np.int32(table.shape[1])
    flat = table.reshape(-1)
    inv_res = 1.0 / resolution_m
    px = np.ascontiguousarray(points_sensor[:, 0])
    py = np.ascontiguousarray(points_sensor[:, 1])
    cells = np.empty(px.shape[0], np.int32)
    out = np.empty(poses_grid.shape[0])
    for i in range(poses_grid.shape[0]):
        cos_yaw = math.cos(poses_grid[i, 2])
        sin_yaw = math.sin(poses_grid[i, 2])
        if yaw_trig is not None:
            yaw_trig[0, i] = cos_yaw
            yaw_trig[1, i] = sin_yaw
        c = cos_yaw * inv_res
        s = sin_yaw * inv_res
        x0 = poses_grid[i, 0] * inv_res
        y0 = poses_grid[i, 1] * inv_res
        for j in range(px.shape[0]):
            # End point in cell units; the clip sends everything outside the map into
            # the table's border (and keeps the float-to-int conversion in range).
            gx = min(max(x0 + c * px[j] - s * py[j], -1.0), w)
            gy = min(max(y0 + s * px[j] + c * py[j], -1.0), h)
            cells[j] = (np.int32(np.floor(gy)) + 1) * row_len + (np.int32(np.floor(gx)) + 1)
        total = 0.0
        for j in range(px.shape[0]):
            total += flat[cells[j]]
        out[i] = total
    return out
