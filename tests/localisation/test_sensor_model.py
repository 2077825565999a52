"""The likelihood-field kernel: the per-beam sums of the plain loop to rounding, and its
table's size limit."""

import math

import numpy as np
import pytest

from testbed.localisation import sensor_model
from testbed.localisation.config import MCLConfig
from testbed.localisation.sensor_model import likelihood_field_table, scan_log_likelihoods
from tests.helpers import box_world
from worlds import InputError, OccupancyGrid


def _plain_loop(table, resolution_m, poses, points):
    """One beam at a time in Python floats, summed in beam order."""
    h, w = table.shape[0] - 2, table.shape[1] - 2
    inv_res = 1.0 / resolution_m
    out = []
    for x, y, yaw in poses:
        c, s = math.cos(yaw) * inv_res, math.sin(yaw) * inv_res
        x0, y0 = x * inv_res, y * inv_res
        total = 0.0
        for px, py in points:
            gx = min(max(x0 + c * px - s * py, -1.0), w)
            gy = min(max(y0 + s * px + c * py, -1.0), h)
            total += float(table[math.floor(gy) + 1, math.floor(gx) + 1])
        out.append(total)
    return np.array(out)


@pytest.mark.numerics
def test_kernel_sums_are_the_plain_loops_within_rounding():
    # Poses inside and outside the map, beam counts from none to more than a vector
    # register's multiple. Both sum the same table cells in beam order (a cell could
    # differ only for an end point within rounding of a cell edge, which these random
    # ones are not): the sums (log-likelihoods of up to 61 beams, can be near 0) within
    # relative 1e-12, absolute 1e-12.
    grid = OccupancyGrid.from_world(box_world(), 0.07)
    table, _ = likelihood_field_table(grid, MCLConfig(), 8.0)
    rng = np.random.default_rng(4)
    width, height = grid.shape[1] * 0.07, grid.shape[0] * 0.07
    for beams in (0, 1, 7, 61):
        poses = np.c_[
            rng.uniform(-1.0, width + 1.0, 40),
            rng.uniform(-1.0, height + 1.0, 40),
            rng.uniform(-math.pi, math.pi, 40),
        ]
        points = rng.uniform(-9.0, 9.0, (beams, 2))
        got = scan_log_likelihoods(table, 0.07, poses, points)
        want = _plain_loop(table, 0.07, poses, points)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        # Asked for them, it hands over the cos and sin of the yaws, the sums unchanged (one
        # code path: bit for bit). Its libm values and numpy's (SIMD kernels on AVX-512)
        # are each within 1 ulp of the exact value: 2 ulps apart at most.
        trig = np.empty((2, len(poses)))
        np.testing.assert_array_equal(scan_log_likelihoods(table, 0.07, poses, points, trig), got)
        np.testing.assert_array_max_ulp(trig[0], np.cos(poses[:, 2]), maxulp=2)
        np.testing.assert_array_max_ulp(trig[1], np.sin(poses[:, 2]), maxulp=2)


def test_a_grid_too_large_for_the_kernels_indices_is_a_clear_error(monkeypatch):
    grid = OccupancyGrid.from_world(box_world(), 0.1)
    monkeypatch.setattr(sensor_model, "_MAX_TABLE_CELLS", grid.cells.size - 1)
    with pytest.raises(InputError, match="too large"):
        likelihood_field_table(grid, MCLConfig(), 8.0)
