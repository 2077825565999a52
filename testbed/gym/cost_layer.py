"""Cost layers: a cost in [0, 1] over the plane, e.g. the alignability cost map."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.records import frozen_array
from worlds.se2 import inverse

# A cost over world points: ``(N, 2)`` metres -> ``(N,)`` costs in [0, 1].
CostFunction = Callable[[NDArray[np.float64]], ArrayLike]


@dataclass(frozen=True, eq=False)
class CostLayer:
    """A cost in ``[0, 1]`` over the plane, sampled on a grid (e.g. an alignability cost map).

    Args:
        values: ``(H, W)`` costs in ``[0, 1]``, finite; ``values[iy, ix]`` with row 0 at
            the bottom, as :class:`~worlds.grid.OccupancyGrid` cells.
        resolution_m: Cell side (m).
        origin: ``(3,)`` world pose of the lower-left corner of cell ``(0, 0)``.
        outside: Cost of points outside the layer (unknown ground counts as risky).
    """

    values: NDArray[np.float64]
    resolution_m: float
    origin: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    outside: float = 1.0

    def __post_init__(self) -> None:
        values = np.asarray(self.values, dtype=float)
        if values.ndim != 2 or values.size == 0:
            raise InputError(
                f"must be a non-empty 2-D array, got {values.shape}", field="cost_layer"
            )
        if not np.all(np.isfinite(values)) or values.min() < 0.0 or values.max() > 1.0:
            raise InputError(
                "costs must be finite and lie in [0, 1]",
                field="cost_layer",
                hint="map the layer to [0, 1] first (e.g. with the alignability to_costmap)",
            )
        if not 0.0 <= self.outside <= 1.0:
            raise InputError(
                f"must lie in [0, 1], got {self.outside!r}", field="cost_layer.outside"
            )
        # The layer's geometry as an (empty) occupancy grid: its transforms are the grid's.
        frame = OccupancyGrid(np.zeros(values.shape, np.int8), self.resolution_m, self.origin)
        object.__setattr__(self, "values", frozen_array(values))
        object.__setattr__(self, "origin", frame.origin)
        object.__setattr__(self, "_frame", frame)
        # The world-to-layer transform as floats for :meth:`at` (one point per env step),
        # cos and sin from numpy as transform_points takes them (libm's may differ by an ulp).
        tx, ty, yaw = inverse(frame.origin).tolist()
        to_layer = (tx, ty, float(np.cos(yaw)), float(np.sin(yaw)))
        object.__setattr__(self, "_to_layer", to_layer)

    @classmethod
    def on(cls, grid: OccupancyGrid, values: ArrayLike, outside: float = 1.0) -> CostLayer:
        """A layer with ``grid``'s geometry; ``values`` must have ``grid.shape``."""
        v = np.asarray(values, dtype=float)
        if v.shape != grid.shape:
            raise InputError(
                f"a {v.shape} cost array does not match the {grid.shape} grid",
                field="cost_layer",
                hint="give a CostLayer(values, resolution_m, origin) for another geometry",
            )
        return cls(v, grid.resolution_m, grid.origin, outside)

    def __call__(self, points_xy: ArrayLike) -> NDArray[np.float64]:
        """Costs at ``(N, 2)`` world points (m), ``(N,)``: the cell under each point."""
        frame: OccupancyGrid = self._frame  # type: ignore[attr-defined]
        cells = frame.world_to_cell(np.asarray(points_xy, dtype=float).reshape(-1, 2))
        ok = frame.in_bounds(cells)
        h, w = frame.shape
        ix = np.clip(cells[:, 0], 0, w - 1)
        iy = np.clip(cells[:, 1], 0, h - 1)
        return np.where(ok, self.values[iy, ix], self.outside)

    def at(self, x: float, y: float) -> float:
        """The cost at one world point ``(x, y)`` (m): :meth:`__call__`'s value, bit for
        bit, without numpy's per-call overhead (a hundredth of the time)."""
        tx, ty, c, s = self._to_layer  # type: ignore[attr-defined]
        # transform_points' operations in its order, so cells match at their edges too.
        ix = math.floor((tx + c * x - s * y) / self.resolution_m)
        iy = math.floor((ty + s * x + c * y) / self.resolution_m)
        h, w = self.values.shape
        if 0 <= ix < w and 0 <= iy < h:
            return float(self.values[iy, ix])
        return float(self.outside)


def as_cost_function(
    layer: CostLayer | ArrayLike | CostFunction | None, grid: OccupancyGrid
) -> CostFunction | None:
    """A cost layer argument as a function of world points (a plain array uses ``grid``)."""
    if layer is None or isinstance(layer, CostLayer):
        return layer
    if callable(layer):
        return layer
    return CostLayer.on(grid, layer)


def layer_costs(layer: CostFunction, points_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(N,)`` costs of a layer at ``(N, 2)`` world points, checked to lie in [0, 1]."""
    c = np.asarray(layer(points_xy), dtype=float).reshape(-1)
    if c.shape != (len(points_xy),) or not np.all((c >= 0.0) & (c <= 1.0)):
        raise InputError(
            "the cost layer must return one cost in [0, 1] per point",
            field="cost_layer",
            hint="clip or rescale it to [0, 1]",
        )
    return c
