"""The planning problem over a grid: validity, exact line integrals of cost, OMPL objectives.

Everything is in the *grid frame* (origin at the lower-left corner of cell ``(0, 0)``, axes
along the grid, metres; the numba kernels take cell units). A disc robot of radius ``r``
is a point in the grid inflated by ``r``; a cell is *blocked* when it is occupied after
inflation or unknown. A point is valid when its cell is not blocked, a straight segment
when every cell it crosses is not blocked: both tests are exact for the rasterised map.
Where a segment passes exactly through a cell corner, the two cells beside the corner
must be free as well, so no path squeezes diagonally between two blocked cells.

The risk-aware objective is ``J = length + weight * integral of risk ds``: a cell
value ``1 + weight * risk`` integrated exactly along each segment over the cells it
crosses (the traversal length in each cell times its value).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from ompl import base as ob
from scipy.ndimage import label

from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.se2 import inverse, segment_lengths, transform_points

# Sentinel of :func:`walk_segment` for a segment that touches a blocked cell.
BLOCKED = -1.0
# Distance to the nearest obstacle at which :func:`open_space_risk` saturates (m).
OPEN_SPACE_SCALE_M = 3.0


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


@numba.njit(cache=True)
def _polyline_walks(values, blocked, points, check):
    """:func:`walk_segment` for every segment of a ``(K, 2)`` polyline in cells, ``(K-1,)``."""
    out = np.empty(max(points.shape[0] - 1, 0))
    for i in range(points.shape[0] - 1):
        out[i] = walk_segment(
            values, blocked, points[i, 0], points[i, 1], points[i + 1, 0], points[i + 1, 1], check
        )
    return out


@dataclass(frozen=True, eq=False)
class CostGrid:
    """A validated planning problem's grid: blocked cells and cost per metre.

    Build with :meth:`build`. Arrays are read-only.

    Args:
        blocked: ``(H, W)`` bool, cells the robot centre may not enter (inflated or unknown).
        risk: ``(H, W)`` float64 risk layer (``>= 0``), zeros when none was given.
        values: ``(H, W)`` float64 ``1 + weight * risk``: objective cost per metre.
        weight: The weight of the risk integral (``>= 0``).
        resolution_m: Cell side (m).
        origin: ``(3,)`` world pose of the grid frame (the map's origin).
    """

    blocked: NDArray[np.bool_]
    risk: NDArray[np.float64]
    values: NDArray[np.float64]
    weight: float
    resolution_m: float
    origin: NDArray[np.float64]

    @classmethod
    def build(
        cls,
        grid: OccupancyGrid,
        cost: ArrayLike | None,
        weight: float,
        robot_radius_m: float,
        allow_unknown: bool = False,
    ) -> CostGrid:
        """Check the inputs and inflate the grid by the robot radius.

        Args:
            grid: The map.
            cost: ``(H, W)`` risk per cell with the grid's shape, finite and ``>= 0``
                (an alignability cost in ``[0, 1]``), or ``None`` for no risk.
            weight: Weight of the risk integral, finite and ``>= 0`` (0 without a layer).
            robot_radius_m: Radius of the disc footprint (m), ``>= 0``.
            allow_unknown: Let paths cross unknown cells (nav2's ``allow_unknown``); by
                default they are blocked and kept at ``robot_radius_m`` like obstacles
                (:meth:`~worlds.grid.OccupancyGrid.traversable`).

        Raises:
            InputError: Naming the bad argument (``cost``, ``weight``, ``robot_radius_m``).
        """
        if not (np.isfinite(weight) and weight >= 0.0):
            raise InputError(f"must be a finite number >= 0, got {weight!r}", field="weight")
        if not (np.isfinite(robot_radius_m) and robot_radius_m >= 0.0):
            raise InputError(
                f"must be a finite radius >= 0 (m), got {robot_radius_m!r}",
                field="robot_radius_m",
            )
        if cost is None:
            risk = np.zeros(grid.shape)
        else:
            risk = np.array(cost, dtype=np.float64)
            if risk.shape != grid.shape:
                raise InputError(
                    f"cost layer has shape {risk.shape}, the grid {grid.shape}",
                    field="cost",
                    hint="build the cost layer over the same occupancy grid (H, W)",
                )
            if not np.isfinite(risk).all():
                raise InputError(
                    f"cost layer has {int((~np.isfinite(risk)).sum())} NaN or infinite cells",
                    field="cost",
                    hint="fill cells without a value, e.g. with the layer's maximum",
                )
            if (risk < 0.0).any():
                raise InputError(
                    f"cost layer has negative cells (min {risk.min():g})",
                    field="cost",
                    hint="costs must be >= 0; shift or clip the layer",
                )
        weight = float(weight) if cost is not None else 0.0
        blocked = ~grid.traversable(robot_radius_m, allow_unknown)
        values = 1.0 + weight * risk
        for a in (blocked, risk, values):
            a.setflags(write=False)
        return cls(blocked, risk, values, weight, grid.resolution_m, grid.origin.copy())

    @property
    def shape(self) -> tuple[int, int]:
        return self.blocked.shape  # type: ignore[return-value]

    @property
    def extent_m(self) -> tuple[float, float]:
        """Width and height of the grid frame's box (m)."""
        h, w = self.shape
        return w * self.resolution_m, h * self.resolution_m

    @property
    def min_value(self) -> float:
        """Smallest cost per metre over free cells: ``J >= min_value * length``."""
        free = self.values[~self.blocked]
        return float(free.min()) if free.size else 1.0

    def to_grid(self, points_xy: ArrayLike) -> NDArray[np.float64]:
        """World points ``(..., 2)`` to the grid frame (m)."""
        return transform_points(inverse(self.origin), np.asarray(points_xy, dtype=float))

    def to_world(self, points_grid: ArrayLike) -> NDArray[np.float64]:
        """Grid-frame points ``(..., 2)`` (m) to the world frame."""
        return transform_points(self.origin, np.asarray(points_grid, dtype=float))

    def cell_of(self, points_grid: ArrayLike) -> NDArray[np.int64]:
        """``(..., 2)`` cell indices ``(ix, iy)`` of grid-frame points (may be outside)."""
        return np.floor(np.asarray(points_grid, dtype=float) / self.resolution_m).astype(np.int64)

    def check_endpoints(self, start: ArrayLike, goal: ArrayLike) -> NDArray[np.float64]:
        """Start and goal in the grid frame, ``(2, 2)`` metres, after checking them.

        Args:
            start, goal: World ``(x, y)`` or ``(x, y, yaw)``; the yaw is ignored.

        Raises:
            InputError: A point is not finite, outside the map, blocked (in an obstacle
                grown by the robot radius, or in unknown space), or the goal cannot be
                reached from the start.
        """
        pts = []
        for name, p in (("start", start), ("goal", goal)):
            a = np.asarray(p, dtype=float).reshape(-1)
            if a.size not in (2, 3) or not np.isfinite(a).all():
                raise InputError(f"must be a finite (x, y) or (x, y, yaw), got {p!r}", field=name)
            pts.append(a[:2])
        points = self.to_grid(np.stack(pts))
        cells = self.cell_of(points)
        h, w = self.shape
        for name, xy, (ix, iy) in zip(("start", "goal"), pts, cells, strict=True):
            where = f"({xy[0]:g}, {xy[1]:g})"
            if not (0 <= ix < w and 0 <= iy < h):
                raise InputError(
                    f"{where} lies outside the map", field=name, hint="pick a point on the map"
                )
            if self.blocked[iy, ix]:
                raise InputError(
                    f"{where} is in collision: an obstacle grown by the robot radius, or "
                    "unknown space",
                    field=name,
                    hint="move it into free space or lower robot_radius_m",
                )
        # Valid segments move between side-adjacent free cells (corners need both sides
        # free), so the 4-connected components of free cells are exactly the reachable sets.
        components, _ = label(~self.blocked)
        (sx, sy), (gx, gy) = cells
        if components[sy, sx] != components[gy, gx]:
            raise InputError(
                f"the goal ({pts[1][0]:g}, {pts[1][1]:g}) cannot be reached from the start "
                f"({pts[0][0]:g}, {pts[0][1]:g}): no free passage wide enough for the robot",
                field="goal",
                hint="pick a goal in the same free region, or lower robot_radius_m",
            )
        return points

    def segment_costs(self, points_grid: ArrayLike) -> NDArray[np.float64]:
        """Objective cost ``J`` of each segment of a grid-frame polyline ``(K, 2)``, ``(K-1,)``."""
        return self._walks(self.values, points_grid, check=False)

    def path_free(self, points_grid: ArrayLike) -> bool:
        """Whether no segment of the grid-frame polyline ``(K, 2)`` touches a blocked cell."""
        walks = self._walks(self.values, points_grid, check=True)
        cells = self.cell_of(points_grid).reshape(-1, 2)
        h, w = self.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < w) & (cells[:, 1] >= 0) & (cells[:, 1] < h)
        return bool(inside.all() and (walks != BLOCKED).all())

    def path_stats(self, points_grid: ArrayLike) -> tuple[float, float, float]:
        """``(length_m, risk_integral, objective)`` of a grid-frame polyline ``(K, 2)``.

        ``risk_integral`` is the exact integral of the risk layer over the path (risk times
        metres); ``objective = length + weight * risk_integral``.
        """
        p = np.asarray(points_grid, dtype=float).reshape(-1, 2)
        length = float(segment_lengths(p).sum())
        risk = float(self._walks(self.risk, p, check=False).sum())
        return length, risk, length + self.weight * risk

    def _walks(self, values: NDArray, points_grid: ArrayLike, check: bool) -> NDArray:
        cells = np.ascontiguousarray(np.asarray(points_grid, float).reshape(-1, 2))
        walks = _polyline_walks(values, self.blocked, cells / self.resolution_m, check)
        return np.where(walks == BLOCKED, BLOCKED, walks * self.resolution_m)


class RiskObjective(ob.PathLengthOptimizationObjective):
    """OMPL objective ``J = length + weight * integral of risk ds``, exact over grid cells.

    A Python subclass of the path-length objective (itself an ``OptimizationObjective``)
    overriding ``motionCost`` and ``motionCostHeuristic``; both are dispatched from C++ in
    ompl 2.0.1 (``StateCostIntegralObjective`` overrides are not, so the integral is done
    here). Since ``J >= length``, what it inherits stays admissible: the Euclidean
    cost-to-go heuristic and the informed sampler over the ellipse of paths no longer than
    the current cost, which Informed RRT* and BIT* use.

    Args:
        si: The OMPL space information; states are grid-frame ``(x, y)`` in metres.
        cost_grid: The cell values ``1 + weight * risk`` and their resolution.
    """

    def __init__(self, si: ob.SpaceInformation, cost_grid: CostGrid) -> None:
        super().__init__(si)
        self._values = cost_grid.values
        self._blocked = cost_grid.blocked
        self._cell_per_m = 1.0 / cost_grid.resolution_m
        self._resolution_m = cost_grid.resolution_m
        self._min_value = cost_grid.min_value
        self.motion_cost_calls = 0

    def motionCost(self, s1: ob.State, s2: ob.State) -> ob.Cost:
        """Exact integral of the cell values along the segment ``s1 -> s2``."""
        self.motion_cost_calls += 1
        k = self._cell_per_m
        integral = walk_segment(
            self._values, self._blocked, s1[0] * k, s1[1] * k, s2[0] * k, s2[1] * k, False
        )
        return ob.Cost(integral * self._resolution_m)

    def motionCostHeuristic(self, s1: ob.State, s2: ob.State) -> ob.Cost:
        """Admissible lower bound: the distance times the smallest cell value."""
        return ob.Cost(self._min_value * math.hypot(s1[0] - s2[0], s1[1] - s2[1]))


class GridMotionValidator(ob.MotionValidator):
    """OMPL motion validator: a segment is valid when it touches no blocked cell (exact).

    Args:
        si: The OMPL space information; states are grid-frame ``(x, y)`` in metres.
        cost_grid: The blocked cells and their resolution.
    """

    def __init__(self, si: ob.SpaceInformation, cost_grid: CostGrid) -> None:
        super().__init__(si)
        self._values = cost_grid.values
        self._blocked = cost_grid.blocked
        self._cell_per_m = 1.0 / cost_grid.resolution_m

    def checkMotion(self, s1: ob.State, s2: ob.State) -> bool:
        k = self._cell_per_m
        walk = walk_segment(
            self._values, self._blocked, s1[0] * k, s1[1] * k, s2[0] * k, s2[1] * k, True
        )
        return walk != BLOCKED


def open_space_risk(
    grid: OccupancyGrid, scale_m: float = OPEN_SPACE_SCALE_M
) -> NDArray[np.float64]:
    """A stand-in risk layer from the map alone, for use until an alignability map is at hand.

    ``min(distance to the nearest occupied cell / scale_m, 1)`` per cell: far from every
    obstacle a lidar sees little to align to. It misses the degeneracy of long straight
    aisles that an alignability map captures.

    Args:
        grid: The map.
        scale_m: Distance at which the risk saturates at 1 (m).

    Returns:
        ``(H, W)`` float64 risk in ``[0, 1]``.
    """
    if not (np.isfinite(scale_m) and scale_m > 0.0):
        raise InputError(f"must be a positive distance (m), got {scale_m!r}", field="scale_m")
    return np.minimum(grid.distance_field / scale_m, 1.0)
