"""Exact line integrals over grid cells: a cell layer, and the upstream cost of a heading.

The kernels of :mod:`planners.objectives` (its module docstring defines the objective):
:func:`walk_segment` integrates a cell layer along a segment exactly (Amanatides-Woo),
:func:`segment_cost` adds the upstream cost of the segment's heading from three cell
layers, :func:`check_dynamics_layer` validates a map of dynamics' layers for them. Numba,
cell units, no Python objects.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError

# Sentinel of :func:`walk_segment` for a segment that touches a blocked cell.
BLOCKED = -1.0
# How a map of dynamics costs a motion; see the module docstring.
DYNAMICS_COSTS = ("intensity", "upstream")
# Upstream layers must satisfy m >= hypot(a, b) (a mixture's weights are >= 0); rounding of
# a file's numbers is allowed this much.
UPSTREAM_SLACK = 1e-6
# Stand-in upstream layers for the kernels when there are none (never read).
NO_FLOW = np.zeros((3, 1, 1))
NO_FLOW.setflags(write=False)


@numba.njit(cache=True, nogil=True)
def walk_segment(values, blocked, x0, y0, x1, y1, check):
    """Exact line integral of ``values`` along a segment, walking its cells (Amanatides-Woo).

    Args:
        values: ``(H, W)`` float64 cell values (cost per unit length).
        blocked: ``(H, W)`` bool, cells the segment must not touch (read when ``check``).
        x0, y0, x1, y1: End points in the grid frame, in cells.
        check: Stop with :data:`BLOCKED` as soon as the segment touches a blocked cell.

    Returns:
        Sum over crossed cells of value times traversal length, in cell units, or
        :data:`BLOCKED`. Indices are clamped to the grid.
    """
    h, w = values.shape
    dx = x1 - x0
    dy = y1 - y0
    ix = min(max(math.floor(x0), 0), w - 1)
    iy = min(max(math.floor(y0), 0), h - 1)
    sx = 1 if dx > 0.0 else -1
    sy = 1 if dy > 0.0 else -1
    # Segment parameter t in [0, 1] at the next x / y cell boundary, and per cell.
    if dx != 0.0:
        tdx = abs(1.0 / dx)
        nx = ((ix + 1 - x0) if dx > 0.0 else (ix - x0)) / dx
    else:
        tdx = np.inf
        nx = np.inf
    if dy != 0.0:
        tdy = abs(1.0 / dy)
        ny = ((iy + 1 - y0) if dy > 0.0 else (iy - y0)) / dy
    else:
        tdy = np.inf
        ny = np.inf
    t = 0.0
    acc = 0.0
    while True:
        if check and blocked[iy, ix]:
            return BLOCKED
        tn = min(nx, ny)
        if tn >= 1.0:
            acc += values[iy, ix] * (1.0 - t)
            break
        acc += values[iy, ix] * (tn - t)
        t = tn
        if nx < ny:
            ix += sx
            nx += tdx
        elif ny < nx:
            iy += sy
            ny += tdy
        else:  # through a corner: the two cells beside it must be free too
            jx = min(max(ix + sx, 0), w - 1)
            jy = min(max(iy + sy, 0), h - 1)
            if check and (blocked[iy, jx] or blocked[jy, ix]):
                return BLOCKED
            ix += sx
            iy += sy
            nx += tdx
            ny += tdy
        ix = min(max(ix, 0), w - 1)
        iy = min(max(iy, 0), h - 1)
    return acc * math.sqrt(dx * dx + dy * dy)


@numba.njit(cache=True, nogil=True)
def segment_cost(values, flow, directional, blocked, x0, y0, x1, y1, check):
    """Objective cost of a segment: :func:`walk_segment` of ``values``, plus the upstream cost.

    Args:
        values, blocked, x0, y0, x1, y1, check: As for :func:`walk_segment`.
        flow: ``(3, H, W)`` weighted upstream layers ``w m, w a, w b`` (read when
            ``directional``).
        directional: Whether to add the upstream integral ``M - A cos(alpha) - B sin(alpha)``
            of the segment's heading ``alpha``.

    Returns:
        The cost in cell units, or :data:`BLOCKED`; without ``directional`` exactly
        :func:`walk_segment`'s value.
    """
    base = walk_segment(values, blocked, x0, y0, x1, y1, check)
    if base == BLOCKED or not directional:
        return base
    dx, dy = x1 - x0, y1 - y0
    length = math.sqrt(dx * dx + dy * dy)
    if length == 0.0:
        return base
    m = walk_segment(flow[0], blocked, x0, y0, x1, y1, False)
    a = walk_segment(flow[1], blocked, x0, y0, x1, y1, False)
    b = walk_segment(flow[2], blocked, x0, y0, x1, y1, False)
    return base + max(m - (a * dx + b * dy) / length, 0.0)


@numba.njit(cache=True)
def polyline_costs(values, flow, directional, blocked, points, check):
    """:func:`segment_cost` for every segment of a ``(K, 2)`` polyline in cells, ``(K-1,)``."""
    out = np.empty(max(points.shape[0] - 1, 0))
    for i in range(points.shape[0] - 1):
        out[i] = segment_cost(
            values,
            flow,
            directional,
            blocked,
            points[i, 0],
            points[i, 1],
            points[i + 1, 0],
            points[i + 1, 1],
            check,
        )
    return out


def check_dynamics_layer(
    shape: tuple[int, int], dynamics: ArrayLike | None, weight: float, kind: str
) -> tuple[NDArray[np.float64], float]:
    """The checked, unweighted dynamics layer and its weight (zeros and 0 without one)."""
    if kind not in DYNAMICS_COSTS:
        raise InputError(
            f"unknown dynamics cost {kind!r}",
            field="dynamics_cost",
            hint=f"use one of {', '.join(DYNAMICS_COSTS)}",
        )
    if not (np.isfinite(weight) and weight >= 0.0):
        raise InputError(f"must be a finite number >= 0, got {weight!r}", field="dynamics_weight")
    if dynamics is None:
        return np.zeros(shape), 0.0
    layer = np.array(dynamics, dtype=np.float64)
    want = shape if kind == "intensity" else (3, *shape)
    if layer.shape != want:
        raise InputError(
            f"{kind} layer has shape {layer.shape}, expected {want}",
            field="dynamics",
            hint="resample the map of dynamics onto the occupancy grid's cells",
        )
    if not np.isfinite(layer).all():
        raise InputError("dynamics layer has NaN or infinite cells", field="dynamics")
    if kind == "intensity" and (layer < 0.0).any():
        raise InputError(
            f"intensity cost has negative cells (min {layer.min():g})", field="dynamics"
        )
    if kind == "upstream" and (layer[0] < np.hypot(layer[1], layer[2]) - UPSTREAM_SLACK).any():
        raise InputError(
            "upstream layers need m >= hypot(a, b) in every cell (non-negative weights)",
            field="dynamics",
        )
    return np.ascontiguousarray(layer), float(weight)
