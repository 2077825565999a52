"""A map of dynamics as layers over an occupancy grid: planner costs and expected occlusion.

- :func:`planner_layer`: the map resampled onto a grid's cells (nearest map cell) for
  :func:`planners.plan`'s ``dynamics`` argument: ``intensity`` as intensity over the map's
  largest (so in ``[0, 1]``, like the alignability cost), ``upstream`` as the three layers
  ``sum pi_k``, ``sum pi_k cos theta_k``, ``sum pi_k sin theta_k``. Unknown cells and cells
  outside the map cost 0: the map has seen nobody there.
- :func:`occlusion_layer`: the expected share of a pose's expected scan that people would
  hide, on the alignability layers' cells (:func:`quality.alignability.layers.layer_cells`).
  People stand where the map's *density* says (people per m², the time-average of how many
  are there, not the passages per second of the intensity) as independent discs of radius
  :data:`PERSON_RADIUS_M`: a beam of range ``r`` then meets ``Poisson(2 R int_0^r rho ds)``
  of them and is blocked with probability ``1 - exp(-2 R int_0^r rho ds)``. The layer is the
  mean of that over the beams with a return (the ones that see the walls), averaged over
  ``headings`` for a lidar narrower than a circle; NaN at a pose whose scan sees nothing.
- :func:`combined_cost`: one risk map from an alignability cost ``c`` in ``[0, 1]`` and the
  occlusion ``o``: ``1 - (1 - c)(1 - o)``. The rule: a scan keeps on average the share
  ``1 - o`` of its wall returns, and the information of a scan grows with its returns, so
  the alignability of the scan that remains is the alignability times ``1 - o``; with ``c``
  falling linearly in alignability, that is the rule above.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from quality.alignability.layers import layer_cells
from quality.dynamics.mod import MapOfDynamics
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec
from worlds.raycast import raycast

# A person's radius for the scan (m): pedsim's agentRadius, HuNavSim's 0.35-0.4 m.
PERSON_RADIUS_M = 0.35
# Density is integrated along a beam in steps of this share of the map's cell.
STEP_PER_CELL = 0.25


def planner_layer(mod: MapOfDynamics, grid: OccupancyGrid, kind: str) -> NDArray[np.float64]:
    """The map of dynamics on ``grid``'s cells: ``(H, W)`` intensity cost or ``(3, H, W)``.

    Raises:
        InputError: ``kind`` unknown, or the map's extent misses the grid (field
            ``dynamics_map``).
    """
    if kind not in ("intensity", "upstream"):
        raise InputError(f"unknown dynamics cost {kind!r}", field="dynamics_cost")
    cells, inside = _cells_on(mod, grid.cell_centers())
    iy, ix = cells[..., 0], cells[..., 1]
    if kind == "intensity":
        rate = np.nan_to_num(mod.intensity, nan=0.0)
        top = rate.max()
        scaled = rate / top if top > 0.0 else rate
        return np.where(inside, scaled[iy, ix], 0.0)
    terms = mod.upstream_terms()[:, iy, ix]
    return np.where(inside[None], terms, 0.0)


def occlusion_layer(
    grid: OccupancyGrid,
    lidar: LidarSpec,
    mod: MapOfDynamics,
    resolution_m: float,
    headings: int = 1,
    person_radius_m: float = PERSON_RADIUS_M,
) -> NDArray[np.float64]:
    """Expected share of the expected scan's wall returns that people would block.

    Args:
        grid: The robot's map (expected scans are cast on it).
        lidar: The lidar.
        mod: The map of dynamics (its density; unknown cells count as empty).
        resolution_m: Layer cell side (m), as the alignability layers'.
        headings: Sensor headings averaged over (1 suffices for a full-circle lidar).
        person_radius_m: Radius of a person's disc (m).

    Returns:
        ``(h, w)`` occlusion in ``[0, 1]`` on the layer cells; NaN off free cells and where
        no beam returns.

    Raises:
        InputError: Bad ``headings`` or radius, or a map of dynamics that misses the grid.
    """
    if headings < 1:
        raise InputError(f"must be >= 1, got {headings!r}", field="headings")
    if not (np.isfinite(person_radius_m) and person_radius_m > 0.0):
        raise InputError(f"must be positive (m), got {person_radius_m!r}", field="person_radius_m")
    centres, free = layer_cells(grid, resolution_m)
    _cells_on(mod, grid.cell_centers())  # the extent check
    xy = centres[free]
    yaws = np.arange(headings) * (2.0 * math.pi / headings)
    poses = np.column_stack([np.repeat(xy, headings, 0), np.tile(yaws, len(xy))])
    ranges = raycast(grid, poses, lidar)
    angles = poses[:, 2:3] + lidar.angles()[None, :]
    density = np.ascontiguousarray(np.nan_to_num(mod.density, nan=0.0))
    blocked = _blocked_share(
        poses[:, :2],
        angles,
        ranges,
        density,
        mod.origin_xy,
        mod.resolution_m,
        STEP_PER_CELL * mod.resolution_m,
        2.0 * person_radius_m,
    )
    per_pose = blocked.reshape(len(xy), headings)
    with np.errstate(invalid="ignore"):
        mean = np.where(np.isnan(per_pose).all(1), np.nan, np.nanmean(per_pose, axis=1))
    out = np.full(free.shape, np.nan)
    out[free] = mean
    return out


def combined_cost(alignability_cost: ArrayLike, occlusion: ArrayLike) -> NDArray[np.float64]:
    """``1 - (1 - c)(1 - o)``: the cost of the scan that remains (see the module docstring).

    NaN occlusion counts as 0 (nothing to hide). Both inputs in ``[0, 1]``, same shape.
    """
    c = np.asarray(alignability_cost, dtype=float)
    o = np.nan_to_num(np.asarray(occlusion, dtype=float), nan=0.0)
    if c.shape != o.shape:
        raise InputError(f"shapes {c.shape} and {o.shape} differ", field="occlusion")
    return 1.0 - (1.0 - c) * (1.0 - o)


def _cells_on(mod: MapOfDynamics, points: NDArray) -> tuple[NDArray, NDArray]:
    """Map cells of ``(..., 2)`` points; InputError when none falls on the map."""
    cells, inside = mod.cells_of(points)
    if not inside.any():
        x0, y0, x1, y1 = mod.extent_xy
        raise InputError(
            f"the map of dynamics covers x {x0:g}..{x1:g}, y {y0:g}..{y1:g} m and misses "
            "the world's map entirely",
            field="dynamics_map",
            hint="build the map of dynamics in the world's frame",
        )
    return cells, inside


@numba.njit(cache=True)
def _blocked_share(xy, angles, ranges, density, origin, res, step, width):
    """``(N,)`` mean over returning beams of ``1 - exp(-width * int rho ds)``; NaN if none."""
    n, b = ranges.shape
    h, w = density.shape
    out = np.empty(n)
    for i in range(n):
        total = 0.0
        count = 0
        for j in range(b):
            r = ranges[i, j]
            if not np.isfinite(r) or r <= 0.0:
                continue
            c, s = math.cos(angles[i, j]), math.sin(angles[i, j])
            k = math.ceil(r / step)
            ds = r / k
            mass = 0.0
            for m in range(k):
                d = (m + 0.5) * ds
                ix = math.floor((xy[i, 0] + d * c - origin[0]) / res)
                iy = math.floor((xy[i, 1] + d * s - origin[1]) / res)
                if 0 <= ix < w and 0 <= iy < h:
                    mass += density[iy, ix] * ds
            total += 1.0 - math.exp(-width * mass)
            count += 1
        out[i] = total / count if count else np.nan
    return out
