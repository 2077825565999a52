"""Sampling a raster layer at points: what :meth:`AlignabilityMap.value_at
<quality.alignability.layers.AlignabilityMap.value_at>` reads, compiled (the introspection
monitor samples one point per check, the cost maps every cell centre)."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def sample_layer(values, evaluated, g, fill, nearest):
    """``(N,)`` values of a layer at ``(N, 2)`` grid-frame points in cell units.

    Args:
        values: ``(h, w)`` layer, row 0 at the bottom.
        evaluated: ``(h, w)`` bool, the cells whose values count.
        g: ``(N, 2)`` C-contiguous points, cell units (a cell's centre is at ``i + 0.5``).
        fill: The value of points outside the grid, not finite, or with no evaluated
            cell among the four around them.
        nearest: The cell the point lies in, instead of bilinear weights over the four
            surrounding cell centres (evaluated ones only).

    One compiled pass: each point's floats go through the operations, in the order, of
    the numpy expressions this replaced (the four corner terms summed from 0 in the order
    (0, 0), (1, 0), (0, 1), (1, 1); ``tests/quality/alignability/test_layers.py`` checks them
    to rounding), without their 30-odd array temporaries (0.14 ms for one point).
    """
    h, w = values.shape
    out = np.empty(g.shape[0])
    for k in range(g.shape[0]):
        gx, gy = g[k, 0], g[k, 1]
        if not (0.0 <= gx <= w and 0.0 <= gy <= h):  # outside, or not finite
            out[k] = fill
        elif nearest:
            out[k] = values[min(max(math.floor(gy), 0), h - 1), min(max(math.floor(gx), 0), w - 1)]
        else:
            u, v = gx - 0.5, gy - 0.5
            i0, j0 = math.floor(u), math.floor(v)
            fu, fv = u - i0, v - j0
            total = 0.0
            weight = 0.0
            for corner in range(4):
                di, dj = corner % 2, corner // 2
                wk = (fu if di else 1 - fu) * (fv if dj else 1 - fv)
                ix = min(max(i0 + di, 0), w - 1)
                iy = min(max(j0 + dj, 0), h - 1)
                wk = wk * evaluated[iy, ix]
                total += wk * values[iy, ix]
                weight += wk
            out[k] = total / weight if weight > 0.0 else fill
    return out
