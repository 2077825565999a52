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

A map of dynamics adds ``dynamics_weight * integral of c ds`` (:data:`DYNAMICS_COSTS`):
``intensity``, a cell layer ``c >= 0`` added to the values and integrated the same way, or
``upstream``, the cost of moving at heading ``alpha`` against the flow,
``c = sum_k pi_k (1 - cos(theta_k - alpha))`` (CLiFF-RRT*'s upstream criterion). Per cell
that is ``m - a cos(alpha) - b sin(alpha)`` with ``m = sum pi_k``, ``a = sum pi_k cos
theta_k``, ``b = sum pi_k sin theta_k``; a straight segment keeps one heading, so its
upstream integral is exactly ``M - A cos(alpha) - B sin(alpha)`` with ``M, A, B`` the line
integrals of the three layers (:func:`segment_cost`). Both costs are ``>= 0``, so
``J >= length`` still holds and the admissible heuristics stay admissible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from ompl import base as ob
from scipy.ndimage import label

from planners.integrals import (
    BLOCKED,
    NO_FLOW,
    check_dynamics_layer,
    polyline_costs,
    segment_cost,
    walk_segment,
)
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.se2 import inverse, segment_lengths, transform_points

# Distance to the nearest obstacle at which :func:`open_space_risk` saturates (m).
OPEN_SPACE_SCALE_M = 3.0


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
        dynamics: The map of dynamics' cost layers, unweighted: ``(H, W)`` intensity cost or
            ``(3, H, W)`` upstream layers ``m, a, b`` (see the module docstring); zeros
            ``(H, W)`` without one.
        dynamics_weight: Its weight (``>= 0``); 0 without a layer.
        dynamics_cost: ``intensity`` or ``upstream`` (:data:`DYNAMICS_COSTS`).
        flow: ``(3, H, W)`` upstream layers times the weight, which the kernels read
            (:data:`~planners.integrals.NO_FLOW` when the cost is not directional).
    """

    blocked: NDArray[np.bool_]
    risk: NDArray[np.float64]
    values: NDArray[np.float64]
    weight: float
    resolution_m: float
    origin: NDArray[np.float64]
    dynamics: NDArray[np.float64]
    dynamics_weight: float
    dynamics_cost: str
    flow: NDArray[np.float64]

    @classmethod
    def build(
        cls,
        grid: OccupancyGrid,
        cost: ArrayLike | None,
        weight: float,
        robot_radius_m: float,
        allow_unknown: bool = False,
        dynamics: ArrayLike | None = None,
        dynamics_weight: float = 0.0,
        dynamics_cost: str = "intensity",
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
            dynamics: A map of dynamics on the grid's cells: ``(H, W)`` intensity cost
                (finite, ``>= 0``) or ``(3, H, W)`` upstream layers, or ``None``.
            dynamics_weight: Its weight, finite and ``>= 0`` (0 without a layer).
            dynamics_cost: ``intensity`` or ``upstream``.

        Raises:
            InputError: Naming the bad argument (``cost``, ``weight``, ``robot_radius_m``,
                ``dynamics``, ``dynamics_weight``, ``dynamics_cost``).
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
        layer, dyn_weight = check_dynamics_layer(
            grid.shape, dynamics, dynamics_weight, dynamics_cost
        )
        blocked = ~grid.traversable(robot_radius_m, allow_unknown)
        values = 1.0 + weight * risk
        flow = NO_FLOW
        if dyn_weight > 0.0 and dynamics_cost == "intensity":
            values = values + dyn_weight * layer
        elif dyn_weight > 0.0:
            flow = dyn_weight * layer
        for a in (blocked, risk, values, layer, flow):
            a.setflags(write=False)
        return cls(
            blocked,
            risk,
            values,
            weight,
            grid.resolution_m,
            grid.origin.copy(),
            layer,
            dyn_weight,
            dynamics_cost,
            flow,
        )

    @property
    def directional(self) -> bool:
        """Whether the objective depends on the heading (a weighted upstream cost)."""
        return self.dynamics_cost == "upstream" and self.dynamics_weight > 0.0

    @property
    def has_cost(self) -> bool:
        """Whether the objective is more than the path length."""
        return self.weight > 0.0 or self.dynamics_weight > 0.0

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
        flow = self.flow if self.directional else None
        return self._walks(self.values, points_grid, check=False, flow=flow)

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
        metres); ``objective = length + weight * risk_integral + dynamics_weight *``
        :meth:`dynamics_integral`.
        """
        p = np.asarray(points_grid, dtype=float).reshape(-1, 2)
        length = float(segment_lengths(p).sum())
        risk = float(self._walks(self.risk, p, check=False).sum())
        objective = length + self.weight * risk
        if self.dynamics_weight > 0.0:
            objective += self.dynamics_weight * self.dynamics_integral(p)
        return length, risk, objective

    def dynamics_integral(self, points_grid: ArrayLike) -> float:
        """Exact integral of the unweighted dynamics cost along a grid-frame polyline ``(K, 2)``."""
        if self.dynamics.ndim == 2:
            return float(self._walks(self.dynamics, points_grid, check=False).sum())
        zeros = np.zeros(self.shape)
        return float(self._walks(zeros, points_grid, check=False, flow=self.dynamics).sum())

    def _walks(
        self, values: NDArray, points_grid: ArrayLike, check: bool, flow: NDArray | None = None
    ) -> NDArray:
        """Segment integrals of ``values`` (plus the upstream cost of ``flow``), in metres."""
        cells = np.ascontiguousarray(np.asarray(points_grid, float).reshape(-1, 2))
        layers = NO_FLOW if flow is None else flow
        walks = polyline_costs(
            values, layers, flow is not None, self.blocked, cells / self.resolution_m, check
        )
        return np.where(walks == BLOCKED, BLOCKED, walks * self.resolution_m)


class RiskObjective(ob.PathLengthOptimizationObjective):
    """OMPL objective ``J = length + weight * integral of risk ds`` (+ the dynamics cost), exact.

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
        self._flow = cost_grid.flow
        self._directional = cost_grid.directional
        self._blocked = cost_grid.blocked
        self._cell_per_m = 1.0 / cost_grid.resolution_m
        self._resolution_m = cost_grid.resolution_m
        self._min_value = cost_grid.min_value
        self.motion_cost_calls = 0

    def motionCost(self, s1: ob.State, s2: ob.State) -> ob.Cost:
        """Exact integral of the cell values (and the upstream cost) along ``s1 -> s2``."""
        self.motion_cost_calls += 1
        k = self._cell_per_m
        integral = segment_cost(
            self._values,
            self._flow,
            self._directional,
            self._blocked,
            s1[0] * k,
            s1[1] * k,
            s2[0] * k,
            s2[1] * k,
            False,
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
