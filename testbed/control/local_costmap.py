"""A rolling local costmap in the robot frame, from the current scan alone.

nav2's local costmap is a rolling window centred on the robot, filled from the live
sensors and independent of the global localisation, so the controller keeps clear of what
the lidar sees even when the estimate is wrong. :class:`LocalCostmap` is that window for
one scan: a square of ``2 * window_m`` per side at ``resolution_m``, centred on the robot
and aligned with its heading; every valid beam end point inside it marks its cell occupied,
and the clearance of a cell is the Euclidean distance from its centre to the nearest
occupied cell's (the obstacle layer and the distance an inflation layer decays over).
Cells outside the window, and cells no beam reached, read as free (nav2's
``track_unknown_space: false``). By default the map holds the current scan only, so it
is "cleared" every step. :class:`ScanMemory` gives it a short memory, as nav2's obstacle
layer has: the end points of the last few scans, moved into the current robot frame by
odometry, minus those a beam of the current scan has passed through (ray-trace clearing:
the beam's return, or its absence within the lidar's range, lies beyond them), until a
recovery clears it.

A few query points (the pursuit arc the controller checks every step) are answered by
brute force against the occupied cells (a compiled loop); many (the sampler's lattice) by
a Euclidean distance transform of the whole window, computed once, on first need. Both
give the same bits (the squared cell distances are exact integers either way).

Frames: the robot frame (x forward, y left, the lidar at the origin facing +x); metres.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import distance_transform_edt

from worlds.lidar import LidarSpec, Scan
from worlds.se2 import inverse, transform_points, wrap_angle

# Above this many (query point, occupied cell) pairs a clearance query builds the
# distance transform instead (about where the transform of a 120 x 120 window costs less).
BRUTE_FORCE_PAIRS = 50_000


class LocalCostmap:
    """The clearance field of one scan around the robot.

    Args:
        scan: The current scan, in the lidar's frame.
        window_m: Half the side of the square window (m).
        resolution_m: Cell side (m).
        remembered: ``(M, 2)`` robot-frame obstacle points of earlier scans
            (:meth:`ScanMemory.update`) marked as well.
        lidar: The lidar, for where it sits on the robot (:meth:`LidarSpec.to_base
            <worlds.lidar.LidarSpec.to_base>`); ``None``: at the robot's centre.
    """

    def __init__(
        self,
        scan: Scan,
        window_m: float,
        resolution_m: float,
        remembered: NDArray[np.float64] | None = None,
        lidar: LidarSpec | None = None,
    ) -> None:
        self.window_m = float(window_m)
        self.resolution_m = float(resolution_m)
        self.cells = max(1, math.ceil(2.0 * self.window_m / self.resolution_m))
        points = scan.points() if lidar is None else lidar.to_base(scan.points())
        if remembered is not None and len(remembered):
            points = np.vstack([points, remembered])
        # Occupied cells as flat indices iy * cells + ix (a cell hit twice, twice).
        self._occupied = _cells_inside(points, self.window_m, self.resolution_m, self.cells)
        self.n_obstacles = len(self._occupied)
        self._grid: NDArray[np.float64] | None = None

    @property
    def clearance_grid(self) -> NDArray[np.float64]:
        """``(cells, cells)`` clearance of every cell (m), rows y, columns x (read-only)."""
        if self._grid is None:
            if self.n_obstacles:
                occupied = np.zeros(self.cells * self.cells, dtype=bool)
                occupied[self._occupied] = True
                edt = distance_transform_edt(~occupied.reshape(self.cells, self.cells))
                self._grid = self._from_cell_distance(edt)
            else:
                self._grid = np.full((self.cells, self.cells), math.inf)
            self._grid.setflags(write=False)
        return self._grid

    def _from_cell_distance(self, cells: NDArray[np.float64]) -> NDArray[np.float64]:
        """Clearance (m) from the distance between cell centres (in cells).

        The exact distance to the nearest point is at most half a cell diagonal off the
        distance between cell centres; subtracting it keeps the clearance conservative.
        """
        slack = 0.5 * math.sqrt(2.0) * self.resolution_m
        return np.maximum(cells * self.resolution_m - slack, 0.0)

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
        flat = pts.reshape(-1, 2)
        if self._grid is None and len(flat) * len(self._occupied) <= BRUTE_FORCE_PAIRS:
            out = _brute_force_clearance(
                flat,
                self.window_m,
                self.resolution_m,
                self.cells,
                self._occupied,
                0.5 * math.sqrt(2.0) * self.resolution_m,
            )
            return out.reshape(pts.shape[:-1])
        ij = self._cell_of(flat)
        inside = np.all((ij >= 0) & (ij < self.cells), axis=1)
        out = np.full(len(ij), math.inf)
        q = ij[inside]
        out[inside] = self.clearance_grid[q[:, 1], q[:, 0]]
        return out.reshape(pts.shape[:-1])


@numba.njit(cache=True)
def _cell(x, y, window_m, resolution_m):
    """The window cell ``(ix, iy)`` of one robot-frame point: :meth:`LocalCostmap._cell_of`
    for one point, for the compiled passes below."""
    return math.floor((x + window_m) / resolution_m), math.floor((y + window_m) / resolution_m)


@numba.njit(cache=True)
def _cells_inside(points, window_m, resolution_m, cells):
    """Flat indices ``iy * cells + ix`` of the window cells of ``(M, 2)`` robot-frame
    points, in order, those outside the window left out (:meth:`LocalCostmap._cell_of`)."""
    out = np.empty(len(points), np.int64)
    n = 0
    for k in range(len(points)):
        ix, iy = _cell(points[k, 0], points[k, 1], window_m, resolution_m)
        if 0 <= ix < cells and 0 <= iy < cells:
            out[n] = iy * cells + ix
            n += 1
    return out[:n]


@numba.njit(cache=True)
def _brute_force_clearance(xy, window_m, resolution_m, cells, occupied, slack_m):
    """Clearance of ``(K, 2)`` robot-frame points against the occupied cells: the
    distance between cell centres (m) less ``slack_m``, floored at 0; ``inf`` outside
    the window or with no occupied cell (:meth:`LocalCostmap._from_cell_distance`)."""
    out = np.full(len(xy), np.inf)
    for k in range(len(xy)):
        ix, iy = _cell(xy[k, 0], xy[k, 1], window_m, resolution_m)
        if len(occupied) == 0 or not (0 <= ix < cells and 0 <= iy < cells):
            continue
        best = -1
        for c in occupied:
            dx, dy = ix - c % cells, iy - c // cells
            d2 = dx * dx + dy * dy
            if best < 0 or d2 < best:
                best = d2
        out[k] = max(math.sqrt(float(best)) * resolution_m - slack_m, 0.0)
    return out


class ScanMemory:
    """The end points of the last few scans, carried by odometry, cleared by free rays.

    Args:
        scans: Earlier scans remembered besides the current one.
        clear_margin_m: A remembered point is cleared when a current beam in its
            direction reaches this much beyond it (m), so the noise of a beam on the same
            obstacle does not clear it.
        lidar: The lidar, for where it sits on the robot; ``None``: at the robot's centre.
    """

    def __init__(self, scans: int, clear_margin_m: float, lidar: LidarSpec | None = None) -> None:
        self.scans = scans
        self.clear_margin_m = clear_margin_m
        self.lidar = lidar
        self._held: list[NDArray[np.float64]] = []  # odometry-frame points, oldest first

    def clear(self) -> None:
        """Forget every remembered point (a recovery's "clear the costmap")."""
        self._held = []

    def update(self, scan: Scan, odom_pose: ArrayLike) -> NDArray[np.float64]:
        """Remember ``scan``; return the earlier scans' points still standing.

        Args:
            scan: The current scan (the lidar's frame).
            odom_pose: ``(3,)`` the odometry pose of the robot it was taken at.

        Returns:
            ``(M, 2)`` points of the remembered scans in the current robot frame, those
            the current beams pass through removed (also from the memory).
        """
        odom = np.asarray(odom_pose, dtype=float).reshape(3)
        held = np.vstack([np.zeros((0, 2)), *self._held])
        local = transform_points(inverse(odom), held)
        standing = ~self._passed_through(scan, local)
        parts = np.split(standing, np.cumsum([len(h) for h in self._held]))[:-1]
        self._held = [h[keep] for h, keep in zip(self._held, parts, strict=True)]
        here = scan.points() if self.lidar is None else self.lidar.to_base(scan.points())
        self._held = [*self._held, transform_points(odom, here)][-self.scans :]
        return local[standing]

    def _passed_through(self, scan: Scan, points: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether the current beam nearest in bearing to each point reaches beyond it
        (``inf``: no return within range, free all the way; a dropped beam clears
        nothing)."""
        if len(points) == 0:
            return np.zeros(0, dtype=bool)
        if self.lidar is not None and self.lidar.mounted:  # bearings and ranges are the lidar's
            points = transform_points(inverse(self.lidar.mount), points)
        order = np.argsort(scan.angles_rad)
        angles = scan.angles_rad[order]
        bearing = np.arctan2(points[:, 1], points[:, 0])
        # The nearest beam is one of the two sorted neighbours (wrapping around).
        above = np.searchsorted(angles, bearing) % len(angles)
        below = (above - 1) % len(angles)
        nearer = np.where(
            np.abs(wrap_angle(bearing - angles[below]))
            < np.abs(wrap_angle(bearing - angles[above])),
            below,
            above,
        )
        beam = scan.ranges_m[order[nearer]]
        with np.errstate(invalid="ignore"):
            return beam > np.hypot(points[:, 0], points[:, 1]) + self.clear_margin_m
