"""A lookup-table ray caster for static grids: one range per cell and angle bin.

:func:`build_range_table` stores, for every cell of an :class:`~worlds.grid.OccupancyGrid`
and each of ``bins`` directions over the full circle, the distance to the first occupied
cell; :meth:`RangeTable.cast` then answers a ray with one load (range_libc's "giant lookup
table", written here in numba). The build does not cast one ray per cell and angle: for
each angle bin it walks parallel lines of cells, one cell apart, across the map once
(a DDA per line), carrying the cells seen since the last occupied one, so that every cell
gets its range from the line through it nearest its centre: ``O(cells x bins)`` in total;
the walk for one direction fills the opposite direction too (the last occupied cell
behind), so half the bins are walked.
:func:`load_or_build` caches tables on disk keyed by a hash of the grid and the bin
count, so a changed grid gets a new table.

Frames and units: tables live in the grid frame in cell units; :meth:`RangeTable.cast`
takes world poses and returns metres. Directions are quantised to the nearest bin
(``2 pi / bins`` wide, bin ``k`` at ``-pi + 2 pi k / bins``, the beams of a full-circle
:class:`~worlds.lidar.LidarSpec` with as many beams); the position inside the cell is
corrected along the ray, not across it. What that costs against the exact
:func:`worlds.raycast.raycast` (measured in ``tests/worlds/test_raycast_table.py`` and
``benchmarks/bench_raycast.py``): on the shipped warehouse at 0.05 m with 360 bins, the
median |dr| is 1 cm, the 95th percentile 0.13 m and the 99th 0.4 m; the tail is beams
grazing a wall or passing a corner, where a fraction of a degree moves the hit a lot.
Memory is ``H x W x bins`` uint16: 2 bytes per cell and bin (the warehouse at 0.05 m and
360 bins: 676 x 808 x 360, 393 MB); ranges are stored in 1/16 cell (3 mm at 0.05 m).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec
from worlds.se2 import as_poses

# Bump when the table's contents change, so tables built by older code are not reused.
TABLE_VERSION = 1
# A table entry with no occupied cell ahead before the ray leaves the grid.
NO_HIT = np.iinfo(np.uint16).max
# Stored ranges are in 1/UNITS_PER_CELL cells (fewer on grids too large for uint16).
UNITS_PER_CELL = 16
CACHE_APP_DIR = "risk-aware-testbed"


@dataclass(frozen=True, eq=False)
class RangeTable:
    """Ranges per cell and angle bin of one grid.

    Args:
        ranges: ``(H, W, bins)`` uint16 ranges from each cell along each bin's direction,
            in ``1 / units_per_cell`` cells, measured from the point nearest the cell's
            centre on the line the build walked; 0 in occupied cells; :data:`NO_HIT` where
            the ray leaves the grid first.
        units_per_cell: Scale of ``ranges``.
        resolution_m: The grid's cell side (m).
        origin: ``(3,)`` the grid's origin pose, world frame.
    """

    ranges: NDArray[np.uint16]
    units_per_cell: int
    resolution_m: float
    origin: NDArray[np.float64]

    @property
    def bins(self) -> int:
        return self.ranges.shape[2]

    @property
    def nbytes(self) -> int:
        """Memory of the table (bytes)."""
        return self.ranges.nbytes

    def cast(
        self, poses: ArrayLike, spec: LidarSpec, angles_rad: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Approximate lidar ranges, the contract of :func:`worlds.raycast.raycast`.

        Args:
            poses: ``(N, 3)`` or ``(3,)`` sensor poses, world frame.
            spec: The lidar; its ``max_range_m`` and beam angles are used.
            angles_rad: ``(B,)`` beam angles in the sensor frame, overriding ``spec``'s.

        Returns:
            ``(N, B)`` ranges in metres (``(B,)`` for one pose); ``inf`` for no hit within
            ``max_range_m`` or from outside the grid, 0 inside an occupied cell.
        """
        try:
            p = as_poses(poses)
        except ValueError as exc:
            raise InputError(str(exc), field="poses") from None
        single = p.ndim == 1
        q = p.reshape(-1, 3)
        angles = spec.angles() if angles_rad is None else np.asarray(angles_rad, dtype=float)
        out = self._lookup_at(q[:, 0], q[:, 1], q[:, 2], angles.reshape(-1), spec.max_range_m)
        return out[0] if single else out

    def cast_one(
        self, x: float, y: float, yaw: float, angles_rad: NDArray[np.float64], max_range_m: float
    ) -> NDArray[np.float64]:
        """:meth:`cast` of one world pose given as floats (a simulator's scan), ``(B,)``
        ranges for the ``(B,)`` beam angles, without a batch's checks: the same numbers."""
        return self._lookup_at(
            np.array([x]), np.array([y]), np.array([yaw]), angles_rad, max_range_m
        )[0]

    def _lookup_at(
        self,
        x: NDArray[np.float64],
        y: NDArray[np.float64],
        yaw: NDArray[np.float64],
        angles_rad: NDArray[np.float64],
        max_range_m: float,
    ) -> NDArray[np.float64]:
        """``(N, B)`` ranges (m) of world poses ``(x, y, yaw)`` ``(N,)`` each."""
        ox, oy, oyaw = (float(v) for v in self.origin)
        c, s = math.cos(oyaw), math.sin(oyaw)
        dx, dy = x - ox, y - oy
        res = self.resolution_m
        return _lookup(
            self.ranges,
            (c * dx + s * dy) / res,
            (-s * dx + c * dy) / res,
            yaw - oyaw,
            np.ascontiguousarray(angles_rad),
            float(self.units_per_cell),
            max_range_m / res,
            res,
        )


def build_range_table(grid: OccupancyGrid, bins: int = 360) -> RangeTable:
    """The lookup table of a grid (see the module docstring for the method and its error).

    Args:
        grid: The map; OCCUPIED cells stop rays, everything else is free.
        bins: Angle bins over the full circle.

    Returns:
        The table; built in parallel over angle bins on numba's threads.
    """
    if bins < 1:
        raise InputError(f"need at least one angle bin, got {bins}", field="bins")
    h, w = grid.shape
    diagonal_cells = math.hypot(h, w)
    units = min(UNITS_PER_CELL, int((NO_HIT - 1) // math.ceil(diagonal_cells + 2)))
    if units < 1:
        raise InputError(
            f"a {h} x {w} grid is too large for a uint16 range table", field="grid.cells"
        )
    planes = _fill_planes(np.ascontiguousarray(grid.occupied), bins, float(units))
    ranges = _interleave(planes)
    ranges.setflags(write=False)
    return RangeTable(ranges, units, float(grid.resolution_m), np.array(grid.origin, float))


def table_key(grid: OccupancyGrid, bins: int) -> str:
    """SHA-256 of what a table depends on: the occupied cells, grid geometry and bins."""
    h = hashlib.sha256(f"range-table-v{TABLE_VERSION}-{bins}".encode())
    h.update(np.ascontiguousarray(grid.occupied).tobytes())
    h.update(np.array(grid.shape, np.int64).tobytes())
    h.update(np.array([grid.resolution_m, *grid.origin], np.float64).tobytes())
    return h.hexdigest()


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/risk-aware-testbed/range-tables`` (``~/.cache`` without it)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / CACHE_APP_DIR / "range-tables"


def load_or_build(
    grid: OccupancyGrid, bins: int = 360, cache_dir: str | Path | None = None
) -> RangeTable:
    """The grid's table from the disk cache when the grid is unchanged, else built and cached.

    The cached file is memory-mapped read-only, so processes on one machine share its
    pages. A cache that cannot be written leaves the built table in memory only.

    Args:
        grid: The map.
        bins: Angle bins over the full circle.
        cache_dir: Folder of the cache (default :func:`default_cache_dir`).
    """
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = folder / f"{table_key(grid, bins)}.npy"
    origin = np.array(grid.origin, float)
    h, w = grid.shape
    if path.is_file():
        try:
            ranges = np.load(path, mmap_mode="r")
        except (OSError, ValueError):
            ranges = None
        if ranges is not None and ranges.shape == (h, w, bins) and ranges.dtype == np.uint16:
            units = min(UNITS_PER_CELL, int((NO_HIT - 1) // math.ceil(math.hypot(h, w) + 2)))
            return RangeTable(ranges, units, float(grid.resolution_m), origin)
    table = build_range_table(grid, bins)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        # Write beside, then rename: a reader never sees half a table.
        with tempfile.NamedTemporaryFile(dir=folder, suffix=".npy.tmp", delete=False) as f:
            np.save(f, table.ranges)
        os.replace(f.name, path)
    except OSError:
        return table
    return table


@numba.njit(parallel=True, cache=True)
def _fill_planes(occupied, bins, units):
    """``(bins, H, W)`` uint16 ranges: per bin, a DDA along every line of cells."""
    h, w = occupied.shape
    planes = np.empty((bins, h, w), np.uint16)
    # With an even count, bin k + bins / 2 looks the opposite way along the same lines:
    # one walk fills both.
    half = bins // 2 if bins % 2 == 0 else 0
    walks = half if half > 0 else bins
    for k in numba.prange(walks):
        theta = -math.pi + 2.0 * math.pi * k / bins
        _fill_one_bin(occupied, theta, units, planes[k], planes[k + half], half > 0)
    return planes


@numba.njit(cache=True)
def _fill_one_bin(occupied, theta, units, plane, plane_back, with_back):
    """One bin's plane (and the opposite bin's, ``with_back``): lines ``p . n = L + 1/2``
    (n the normal of the direction ``d``) walked along ``d``; a free cell takes its range
    from the line nearest its centre (``L = floor(centre . n)``), which crosses it: ahead,
    at the next occupied cell's entry; behind, at the last occupied cell's exit."""
    h, w = occupied.shape
    dx, dy = math.cos(theta), math.sin(theta)
    nx, ny = -dy, dx
    # Normal coordinates of the grid's corners bound the lines that cross it.
    u_lo = min(0.0, w * nx, h * ny, w * nx + h * ny)
    u_hi = max(0.0, w * nx, h * ny, w * nx + h * ny)
    pending_x = np.empty(h + w + 4, np.int64)
    pending_y = np.empty(h + w + 4, np.int64)
    for iy in range(h):
        for ix in range(w):
            plane[iy, ix] = 0 if occupied[iy, ix] else NO_HIT
            if with_back:
                plane_back[iy, ix] = plane[iy, ix]
    for line in range(math.floor(u_lo) - 1, math.ceil(u_hi) + 1):
        u = line + 0.5
        ox, oy = u * nx, u * ny  # the line is (ox, oy) + s (dx, dy)
        # Clip s to the grid's box [0, w] x [0, h] (slab method).
        s0, s1 = -np.inf, np.inf
        if dx != 0.0:
            a, b = (0.0 - ox) / dx, (w - ox) / dx
            s0, s1 = max(s0, min(a, b)), min(s1, max(a, b))
        elif not 0.0 <= ox <= w:
            continue
        if dy != 0.0:
            a, b = (0.0 - oy) / dy, (h - oy) / dy
            s0, s1 = max(s0, min(a, b)), min(s1, max(a, b))
        elif not 0.0 <= oy <= h:
            continue
        if not s0 < s1:
            continue
        # Start inside the first cell (a hair past the entry) and walk the DDA.
        s = s0
        x, y = ox + (s0 + 1e-9) * dx, oy + (s0 + 1e-9) * dy
        ix = min(max(math.floor(x), 0), w - 1)
        iy = min(max(math.floor(y), 0), h - 1)
        step_x = 1 if dx > 0.0 else -1
        step_y = 1 if dy > 0.0 else -1
        inv_dx = 1.0 / abs(dx) if dx != 0.0 else np.inf
        inv_dy = 1.0 / abs(dy) if dy != 0.0 else np.inf
        next_x = ((ix + 1 - ox) / dx if dx > 0.0 else (ix - ox) / dx) if dx != 0.0 else np.inf
        next_y = ((iy + 1 - oy) / dy if dy > 0.0 else (iy - oy) / dy) if dy != 0.0 else np.inf
        n_pending = 0
        last_exit = -np.inf
        while True:
            blocked = occupied[iy, ix]
            if blocked:
                for m in range(n_pending):
                    px, py = pending_x[m], pending_y[m]
                    centre_s = (px + 0.5) * dx + (py + 0.5) * dy
                    r = (s - centre_s) * units
                    plane[py, px] = min(max(round(r), 0), NO_HIT - 1)
                n_pending = 0
            elif math.floor((ix + 0.5) * nx + (iy + 0.5) * ny) == line:
                pending_x[n_pending] = ix
                pending_y[n_pending] = iy
                n_pending += 1
                if with_back and last_exit > -np.inf:
                    r = ((ix + 0.5) * dx + (iy + 0.5) * dy - last_exit) * units
                    plane_back[iy, ix] = min(max(round(r), 0), NO_HIT - 1)
            if next_x < next_y:
                s = next_x
                next_x += inv_dx
                ix += step_x
            else:
                s = next_y
                next_y += inv_dy
                iy += step_y
            if blocked:
                last_exit = s
            if s >= s1 or ix < 0 or iy < 0 or ix >= w or iy >= h:
                break


@numba.njit(parallel=True, cache=True)
def _interleave(planes):
    """``(bins, H, W)`` to ``(H, W, bins)``: a scan's beams from one cell are contiguous."""
    bins, h, w = planes.shape
    out = np.empty((h, w, bins), np.uint16)
    for iy in numba.prange(h):
        for k in range(bins):
            for ix in range(w):
                out[iy, ix, k] = planes[k, iy, ix]
    return out


@numba.njit(inline="always")
def _wrap_bin(k, bins):
    """``k % bins`` (Python's, non-negative), by one addition or subtraction for the bins of
    wrapped angles: an integer division per ray cost a fifth of the lookup."""
    if k >= bins:
        k -= bins
        return k if k < bins else k % bins
    if k < 0:
        k += bins
        return k if k >= 0 else k % bins
    return k


@numba.njit(cache=True)
def _lookup(ranges, px, py, yaw, beams, units, t_max, resolution_m):
    """Ranges (m) of every pose's beams: nearest bin, corrected along the ray for the
    position inside the cell; poses in the grid frame in cell units."""
    h, w, bins = ranges.shape
    n, n_beams = px.shape[0], beams.shape[0]
    out = np.empty((n, n_beams))
    bin_rad = 2.0 * math.pi / bins
    cos_bin = np.empty(bins)
    sin_bin = np.empty(bins)
    for k in range(bins):
        cos_bin[k] = math.cos(-math.pi + bin_rad * k)
        sin_bin[k] = math.sin(-math.pi + bin_rad * k)
    for i in range(n):
        x, y = px[i], py[i]
        if not (0.0 <= x < w and 0.0 <= y < h):
            out[i, :] = np.inf
            continue
        ix, iy = int(x), int(y)
        fx, fy = x - ix - 0.5, y - iy - 0.5
        for j in range(n_beams):
            k = _wrap_bin(math.floor((yaw[i] + beams[j] + math.pi) / bin_rad + 0.5), bins)
            v = ranges[iy, ix, k]
            if v == NO_HIT:
                out[i, j] = np.inf
                continue
            if v == 0:
                out[i, j] = 0.0
                continue
            t = max(v / units - (fx * cos_bin[k] + fy * sin_bin[k]), 0.0)
            out[i, j] = t * resolution_m if t <= t_max else np.inf
    return out
