"""Occupancy grids: ROS map_server files, rasterised worlds, distance fields, inflation.

Cells follow the ROS ``nav_msgs/OccupancyGrid`` convention: ``cells[iy, ix]`` with row 0
at the bottom (``y = origin_y``), values :data:`FREE` (0), :data:`OCCUPIED` (100) and
:data:`UNKNOWN` (-1). ``origin`` is the world pose of the lower-left corner of cell
``(0, 0)``, as in a map YAML. Image files store rows top-down; loading and saving flip.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError
from worlds.se2 import as_poses, compose, inverse, transform_points

FREE = 0
OCCUPIED = 100
UNKNOWN = -1


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2D occupancy grid.

    Args:
        cells: ``(H, W)`` int8 array of FREE / OCCUPIED / UNKNOWN, row 0 at the bottom.
        resolution_m: Cell side in metres.
        origin: ``(3,)`` world pose ``(x, y, yaw)`` of the lower-left corner of cell (0, 0).
    """

    cells: NDArray[np.int8]
    resolution_m: float
    origin: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        cells = np.asarray(self.cells)
        if cells.ndim != 2 or cells.size == 0:
            raise InputError(f"cells must be a non-empty 2-D array, got {cells.shape}", field="cells")
        if not np.all(np.isin(cells, (FREE, OCCUPIED, UNKNOWN))):
            raise InputError("cells must be FREE (0), OCCUPIED (100) or UNKNOWN (-1)", field="cells")
        if not (np.isfinite(self.resolution_m) and self.resolution_m > 0.0):
            raise InputError(
                f"resolution must be a positive number of metres, got {self.resolution_m!r}",
                field="resolution",
            )
        cells = cells.astype(np.int8)
        cells.setflags(write=False)
        object.__setattr__(self, "cells", cells)
        object.__setattr__(self, "resolution_m", float(self.resolution_m))
        object.__setattr__(self, "origin", as_poses(self.origin).reshape(3).copy())

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, OccupancyGrid)
            and self.resolution_m == other.resolution_m
            and np.array_equal(self.origin, other.origin)
            and np.array_equal(self.cells, other.cells)
        )

    __hash__ = None  # type: ignore[assignment]

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` in cells."""
        return self.cells.shape  # type: ignore[return-value]

    @property
    def size_m(self) -> tuple[float, float]:
        """Width and height in metres."""
        h, w = self.shape
        return w * self.resolution_m, h * self.resolution_m

    @property
    def occupied(self) -> NDArray[np.bool_]:
        return self.cells == OCCUPIED

    @property
    def free(self) -> NDArray[np.bool_]:
        return self.cells == FREE

    @property
    def unknown(self) -> NDArray[np.bool_]:
        return self.cells == UNKNOWN

    def to_grid_frame(self, points_xy: ArrayLike) -> NDArray[np.float64]:
        """World points to metric coordinates in the grid frame (origin at cell (0, 0)'s corner)."""
        return transform_points(inverse(self.origin), np.asarray(points_xy, dtype=float))

    def poses_to_grid_frame(self, poses: ArrayLike) -> NDArray[np.float64]:
        """World poses ``(..., 3)`` to poses in the grid frame."""
        return compose(inverse(self.origin), as_poses(poses))

    def world_to_cell(self, points_xy: ArrayLike) -> NDArray[np.int64]:
        """Cell indices ``(..., 2)`` as ``(ix, iy)`` of world points; may lie outside the grid."""
        g = self.to_grid_frame(points_xy)
        return np.floor(g / self.resolution_m).astype(np.int64)

    def cell_to_world(self, cells_ixy: ArrayLike) -> NDArray[np.float64]:
        """World coordinates ``(..., 2)`` of the centres of cells given as ``(ix, iy)``."""
        c = (np.asarray(cells_ixy, dtype=float) + 0.5) * self.resolution_m
        return transform_points(self.origin, c)

    def in_bounds(self, cells_ixy: ArrayLike) -> NDArray[np.bool_]:
        """Whether ``(ix, iy)`` indices lie inside the grid."""
        c = np.asarray(cells_ixy)
        h, w = self.shape
        return (c[..., 0] >= 0) & (c[..., 0] < w) & (c[..., 1] >= 0) & (c[..., 1] < h)

    def values_at(self, points_xy: ArrayLike) -> NDArray[np.int8]:
        """Cell values at world points; UNKNOWN outside the grid."""
        c = self.world_to_cell(points_xy)
        ok = self.in_bounds(c)
        h, w = self.shape
        ix = np.clip(c[..., 0], 0, w - 1)
        iy = np.clip(c[..., 1], 0, h - 1)
        return np.where(ok, self.cells[iy, ix], UNKNOWN).astype(np.int8)

    def cell_centers(self) -> NDArray[np.float64]:
        """World coordinates of every cell centre, ``(H, W, 2)``."""
        h, w = self.shape
        iy, ix = np.mgrid[0:h, 0:w]
        return self.cell_to_world(np.stack([ix, iy], axis=-1))

    @cached_property
    def distance_field(self) -> NDArray[np.float64]:
        """``(H, W)`` metres from each cell centre to the nearest occupied cell centre.

        Zero on occupied cells; ``inf`` everywhere when nothing is occupied.
        """
        from scipy.ndimage import distance_transform_edt

        occ = self.occupied
        if not occ.any():
            dist = np.full(self.shape, np.inf)
        else:
            dist = distance_transform_edt(~occ) * self.resolution_m
        dist.setflags(write=False)
        return dist
