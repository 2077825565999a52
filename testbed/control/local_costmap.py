"""A rolling local costmap in the robot frame, from the current scan alone.

nav2's local costmap is a rolling window centred on the robot, filled from the live
sensors and independent of the global localisation, so the controller keeps clear of what
the lidar sees even when the estimate is wrong. :class:`LocalCostmap` is that window for
one scan: a square of ``2 * window_m`` per side at ``resolution_m``, centred on the robot
and aligned with its heading; every valid beam end point inside it marks its cell occupied,
and a Euclidean distance transform gives the clearance of every cell (the obstacle layer
and the distance an inflation layer decays over). Cells outside the window, and cells no
beam reached, read as free (nav2's ``track_unknown_space: false``). Holding only the
current scan, the map is "cleared" every step; there is no stale obstacle to clear.

Frames: the robot frame (x forward, y left, the lidar at the origin facing +x); metres.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import distance_transform_edt

from worlds.lidar import Scan


class LocalCostmap:
    """The clearance field of one scan around the robot.

    Args:
        scan: The current scan; its sensor frame is the robot frame.
        window_m: Half the side of the square window (m).
        resolution_m: Cell side (m).
    """

    def __init__(self, scan: Scan, window_m: float, resolution_m: float) -> None:
        self.window_m = float(window_m)
        self.resolution_m = float(resolution_m)
        self.cells = max(1, math.ceil(2.0 * self.window_m / self.resolution_m))
        points = scan.points()
        ij = self._cell_of(points)
        inside = np.all((ij >= 0) & (ij < self.cells), axis=1)
        occupied = np.zeros((self.cells, self.cells), dtype=bool)
        occupied[ij[inside, 1], ij[inside, 0]] = True
        self.n_obstacles = int(inside.sum())
        # The exact distance to the nearest point is at most half a cell diagonal off the
        # distance between cell centres; subtracting it keeps the clearance conservative.
        slack = 0.5 * math.sqrt(2.0) * self.resolution_m
        if self.n_obstacles:
            dist = distance_transform_edt(~occupied) * self.resolution_m - slack
            self.clearance_grid = np.maximum(dist, 0.0)
        else:
            self.clearance_grid = np.full((self.cells, self.cells), math.inf)
        self.clearance_grid.setflags(write=False)

    def _cell_of(self, xy: NDArray[np.float64]) -> NDArray[np.int64]:
        return np.floor((xy + self.window_m) / self.resolution_m).astype(np.int64)

    def clearance(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Distance from robot-frame points to the nearest obstacle seen (m).

        Args:
            xy: ``(..., 2)`` robot-frame points (m).

        Returns:
            ``(...)`` clearances; ``inf`` outside the window.
        """
        pts = np.asarray(xy, dtype=float)
        ij = self._cell_of(pts.reshape(-1, 2))
        inside = np.all((ij >= 0) & (ij < self.cells), axis=1)
        out = np.full(len(ij), math.inf)
        out[inside] = self.clearance_grid[ij[inside, 1], ij[inside, 0]]
        return out.reshape(pts.shape[:-1])
