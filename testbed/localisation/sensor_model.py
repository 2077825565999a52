"""The lidar sensor models of MCL: the likelihood field (Probabilistic Robotics, table 6.3)
and its kernel, nav2's beam skipping on it, and the beam model (table 6.1) whose
``z_short`` term explains readings cut short by people."""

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


# nav2's pf.c: the cloud has converged when every particle lies within this of the mean in
# x and in y (m) (``pf->dist_threshold``); beam skipping waits for it.
CONVERGED_DIST_M = 0.5


@numba.njit(cache=True)
def beam_end_values(
    table: NDArray[np.float64],
    resolution_m: float,
    poses_grid: NDArray[np.float64],
    points_sensor: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``(N, B)`` table values of every beam's end point for every pose: the terms that
    :func:`scan_log_likelihoods` sums (same arguments, same lookup)."""
    h, w = table.shape[0] - 2, table.shape[1] - 2
    inv_res = 1.0 / resolution_m
    out = np.empty((poses_grid.shape[0], points_sensor.shape[0]))
    for i in range(poses_grid.shape[0]):
        c = math.cos(poses_grid[i, 2]) * inv_res
        s = math.sin(poses_grid[i, 2]) * inv_res
        x0 = poses_grid[i, 0] * inv_res
        y0 = poses_grid[i, 1] * inv_res
        for j in range(points_sensor.shape[0]):
            px, py = points_sensor[j, 0], points_sensor[j, 1]
            gx = min(max(x0 + c * px - s * py, -1.0), w)
            gy = min(max(y0 + s * px + c * py, -1.0), h)
            out[i, j] = table[int(np.floor(gy)) + 1, int(np.floor(gx)) + 1]
    return out


def beam_skip_log_likelihoods(
    values: NDArray[np.float64], config: MCLConfig, near_value: float, converged: bool
) -> NDArray[np.float64]:
    """nav2's beam skipping on ``(N, B)`` per-beam log-likelihoods (:func:`beam_end_values`).

    A beam counts when more than ``beam_skip_threshold`` of the particles put its end point
    within ``beam_skip_distance`` of the map (its value at least ``near_value``, the table's
    value at that distance: the table falls with the distance), unless the cloud has not
    ``converged`` or ``beam_skip_error_threshold`` or more of the beams would be skipped
    (then every beam counts). Returns ``(N,)`` sums over the counted beams.
    """
    if not converged or values.shape[1] == 0:
        return values.sum(axis=1)
    agree = (values >= near_value).mean(axis=0)
    keep = agree > config.beam_skip_threshold
    if 1.0 - keep.mean() >= config.beam_skip_error_threshold:
        return values.sum(axis=1)
    return values[:, keep].sum(axis=1)


def likelihood_at_distance(config: MCLConfig, distance_m: float, max_range_m: float) -> float:
    """The likelihood field's per-beam log-likelihood at ``distance_m`` from the map."""
    sigma = config.sigma_hit
    d = min(distance_m, config.laser_likelihood_max_dist)
    gauss = math.exp(-0.5 * (d / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
    value = config.z_hit * gauss + config.z_rand / max_range_m
    return math.log(value) if value > 0.0 else _LOG_LIKELIHOOD_FLOOR


def beam_model_log_likelihoods(
    expected_m: NDArray[np.float64],
    observed_m: NDArray[np.float64],
    config: MCLConfig,
    max_range_m: float,
) -> NDArray[np.float64]:
    """The beam model (Probabilistic Robotics table 6.1, nav2 ``beam_model.cpp``'s mixture).

    Args:
        expected_m: ``(N, B)`` ray-cast ranges ``z*`` from each pose (``inf``: nothing in
            range, taken as ``max_range_m``).
        observed_m: ``(B,)`` measured ranges (``inf``: no return, taken as ``max_range_m``).
        config: ``z_hit``, ``z_short``, ``z_max``, ``z_rand``, ``sigma_hit``, ``lambda_short``.
        max_range_m: The lidar's maximum range (m).

    Returns:
        ``(N,)`` sums over beams of ``log(z_hit N(z - z*; sigma_hit) + z_short lambda_short
        exp(-lambda_short z) [z < z*] + z_max [z >= max] + z_rand / max [z < max])``.
    """
    z = np.minimum(observed_m, max_range_m)[None, :]
    z_star = np.minimum(expected_m, max_range_m)
    sigma = config.sigma_hit
    p = config.z_hit * np.exp(-0.5 * ((z - z_star) / sigma) ** 2) / (math.sqrt(2 * math.pi) * sigma)
    short = config.z_short * config.lambda_short * np.exp(-config.lambda_short * z)
    p = p + np.where(z < z_star, short, 0.0)
    p = p + np.where(z >= max_range_m, config.z_max, config.z_rand / max_range_m)
    return np.log(np.maximum(p, np.finfo(float).tiny)).sum(axis=1)
