"""Top-down frames of a navigation episode, rasterised with numpy (no matplotlib per frame).

A :class:`Canvas` holds what never changes during an episode: the map (and an optional
cost layer tinting the free space) as an ``(H, W, 3)`` image and the world-to-pixel
transform. :func:`render_frame` copies that background and paints the moving parts on
the copy: a planned path, the driven trail, lidar beams, particles, the goal, the robot
and the pose estimate. Every primitive is vectorised: lines become evenly spaced pixel
samples (one array for all segments), discs are precomputed offset stencils.

Pixels: row 0 is the top of the image (the world's ``y_max``), column 0 its left
(``x_min``); one pixel is ``1 / pixels_per_m`` metres square.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError
from worlds.grid import OccupancyGrid

# Colours, RGB.
FREE_RGB = np.array([255, 255, 255], np.uint8)
OCCUPIED_RGB = np.array([60, 60, 60], np.uint8)
UNKNOWN_RGB = np.array([170, 170, 170], np.uint8)
# Free space tinted towards this colour where the cost layer is 1.
HIGH_COST_RGB = np.array([230, 60, 60], np.uint8)
PATH_RGB = np.array([40, 90, 220], np.uint8)
TRAIL_RGB = np.array([120, 170, 255], np.uint8)
BEAM_RGB = np.array([190, 235, 190], np.uint8)
HIT_RGB = np.array([20, 150, 40], np.uint8)
PARTICLE_RGB = np.array([255, 150, 0], np.uint8)
GOAL_RGB = np.array([0, 170, 90], np.uint8)
ROBOT_RGB = np.array([30, 30, 160], np.uint8)
HEADING_RGB = np.array([255, 255, 255], np.uint8)
ESTIMATE_RGB = np.array([220, 0, 200], np.uint8)

# Discs are at least this many pixels in radius, so a robot stays visible on coarse canvases.
MIN_DISC_RADIUS_PX = 2.0
# Line samples are at most this far apart (px), so a rasterised line has no gaps.
LINE_SAMPLE_SPACING_PX = 0.7
# Frames larger than this on either side are refused: they are slow and never needed (px).
MAX_SIDE_PX = 4096

# A cost function over world points: ``(N, 2)`` metres -> ``(N,)`` costs in [0, 1].
CostFunction = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True, eq=False)
class Canvas:
    """The static background of every frame and the world-to-pixel transform.

    Args:
        background: ``(H, W, 3)`` uint8 image, row 0 at the top; read-only.
        x_min_m: World x of the image's left edge (m).
        y_max_m: World y of the image's top edge (m).
        pixels_per_m: Scale (px / m).
    """

    background: NDArray[np.uint8]
    x_min_m: float
    y_max_m: float
    pixels_per_m: float

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` in pixels."""
        return self.background.shape[:2]  # type: ignore[return-value]

    def to_pixels(self, points_xy: ArrayLike) -> NDArray[np.float64]:
        """World points ``(N, 2)`` (m) to continuous pixel coordinates ``(N, 2)`` (col, row)."""
        p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        col = (p[:, 0] - self.x_min_m) * self.pixels_per_m
        row = (self.y_max_m - p[:, 1]) * self.pixels_per_m
        return np.column_stack([col, row])


def make_canvas(
    grid: OccupancyGrid, pixels_per_m: float, cost: CostFunction | None = None
) -> Canvas:
    """Rasterise a map (and a cost layer) once, as the background of every frame.

    Each pixel takes the value of the grid cell under its centre (nearest neighbour), so
    any scale works; the canvas covers the grid's axis-aligned bounding box.

    Args:
        grid: The map; free, occupied and unknown cells get their own colours.
        pixels_per_m: Scale (px / m), positive.
        cost: Optional cost over world points; free pixels are tinted from white
            (cost 0) to :data:`HIGH_COST_RGB` (cost 1).

    Raises:
        InputError: A bad scale, or a frame larger than :data:`MAX_SIDE_PX`.
    """
    if not (np.isfinite(pixels_per_m) and pixels_per_m > 0.0):
        raise InputError(f"must be a positive number, got {pixels_per_m!r}", field="pixels_per_m")
    h, w = grid.shape
    corners = grid.cell_to_world(np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5]]))
    corners = np.vstack([corners, grid.cell_to_world([[w - 0.5, h - 0.5]])])
    x_min, y_min = corners.min(axis=0)
    x_max, y_max = corners.max(axis=0)
    width = max(1, int(np.ceil((x_max - x_min) * pixels_per_m)))
    height = max(1, int(np.ceil((y_max - y_min) * pixels_per_m)))
    if max(width, height) > MAX_SIDE_PX:
        raise InputError(
            f"a {width} x {height} px frame is too large",
            field="pixels_per_m",
            hint=f"lower the scale so that no side exceeds {MAX_SIDE_PX} px",
        )
    rows, cols = np.mgrid[0:height, 0:width]
    centres = np.column_stack(
        [x_min + (cols.ravel() + 0.5) / pixels_per_m, y_max - (rows.ravel() + 0.5) / pixels_per_m]
    )
    values = grid.values_at(centres)
    image = np.empty((len(centres), 3), np.uint8)
    image[:] = UNKNOWN_RGB
    free = values == 0
    image[values == 100] = OCCUPIED_RGB
    if cost is None:
        image[free] = FREE_RGB
    else:
        c = np.clip(np.asarray(cost(centres[free]), dtype=float).reshape(-1), 0.0, 1.0)[:, None]
        image[free] = np.round((1.0 - c) * FREE_RGB + c * HIGH_COST_RGB).astype(np.uint8)
    background = image.reshape(height, width, 3)
    background.setflags(write=False)
    return Canvas(background, float(x_min), float(y_max), float(pixels_per_m))


def render_frame(
    canvas: Canvas,
    pose_true: ArrayLike,
    robot_radius_m: float,
    *,
    goal_xy: ArrayLike | None = None,
    goal_radius_m: float = 0.0,
    pose_estimate: ArrayLike | None = None,
    hits_xy: ArrayLike | None = None,
    trail_xy: ArrayLike | None = None,
    path_xy: ArrayLike | None = None,
    particles_xy: ArrayLike | None = None,
) -> NDArray[np.uint8]:
    """One top-down frame: a new ``(H, W, 3)`` uint8 image; the canvas is not modified.

    Args:
        canvas: Background and transform from :func:`make_canvas`.
        pose_true: ``(3,)`` true robot pose, world frame (m, m, rad): a filled disc with
            a heading tick.
        robot_radius_m: Disc radius (m).
        goal_xy: ``(2,)`` goal position (m): a green disc of ``goal_radius_m``.
        goal_radius_m: Radius of the goal disc (m); at least a few pixels are drawn.
        pose_estimate: ``(3,)`` estimated pose: a magenta ring with a heading tick.
        hits_xy: ``(B, 2)`` lidar end points, world frame: beams drawn from the true pose.
        trail_xy: ``(T, 2)`` positions driven so far: a light-blue polyline.
        path_xy: ``(K, 2)`` planned path: a blue polyline.
        particles_xy: ``(N, 2)`` particle positions: orange dots.
    """
    frame = canvas.background.copy()
    pose = np.asarray(pose_true, dtype=float).reshape(3)
    ppm = canvas.pixels_per_m
    if path_xy is not None:
        _paint_polyline(frame, canvas.to_pixels(path_xy), PATH_RGB)
    if trail_xy is not None:
        _paint_polyline(frame, canvas.to_pixels(trail_xy), TRAIL_RGB)
    if hits_xy is not None:
        hits = canvas.to_pixels(hits_xy)
        origin = np.broadcast_to(canvas.to_pixels(pose[:2]), hits.shape)
        _paint(frame, _segment_samples(origin, hits), BEAM_RGB)
        _paint(frame, hits, HIT_RGB)
    if particles_xy is not None:
        _paint(frame, canvas.to_pixels(particles_xy), PARTICLE_RGB)
    if goal_xy is not None:
        goal_px = canvas.to_pixels(goal_xy)
        _paint(frame, goal_px + _disc_offsets(goal_radius_m * ppm, filled=False), GOAL_RGB)
        _paint(frame, goal_px + _disc_offsets(0.5 * MIN_DISC_RADIUS_PX, filled=True), GOAL_RGB)
    robot_px = canvas.to_pixels(pose[:2])
    _paint(frame, robot_px + _disc_offsets(robot_radius_m * ppm, filled=True), ROBOT_RGB)
    _paint(frame, _heading_tick(canvas, pose, robot_radius_m), HEADING_RGB)
    if pose_estimate is not None:
        est = np.asarray(pose_estimate, dtype=float).reshape(3)
        est_px = canvas.to_pixels(est[:2])
        _paint(frame, est_px + _disc_offsets(robot_radius_m * ppm, filled=False), ESTIMATE_RGB)
        _paint(frame, _heading_tick(canvas, est, robot_radius_m), ESTIMATE_RGB)
    return frame


def _paint(frame: NDArray[np.uint8], points_px: NDArray[np.float64], rgb: NDArray) -> None:
    """Set the pixels under ``(N, 2)`` (col, row) points to ``rgb``; points off the frame are
    skipped. Writes into ``frame``, which :func:`render_frame` owns."""
    h, w = frame.shape[:2]
    ij = np.floor(points_px).astype(np.int64)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    frame[ij[ok, 1], ij[ok, 0]] = rgb


def _segment_samples(starts: NDArray[np.float64], ends: NDArray[np.float64]) -> NDArray:
    """Evenly spaced points along every segment ``starts[k] -> ends[k]`` (px), all at once.

    Segment ``k`` gets ``n_k = ceil(length_k / spacing) + 1`` samples, end points included.
    """
    if len(starts) == 0:
        return np.zeros((0, 2))
    delta = ends - starts
    n = np.ceil(np.hypot(delta[:, 0], delta[:, 1]) / LINE_SAMPLE_SPACING_PX).astype(np.int64) + 1
    seg = np.repeat(np.arange(len(starts)), n)
    first = np.repeat(np.cumsum(n) - n, n)
    t = (np.arange(len(seg)) - first) / np.maximum(n[seg] - 1, 1)
    return starts[seg] + t[:, None] * delta[seg]


def _paint_polyline(frame: NDArray[np.uint8], points_px: NDArray[np.float64], rgb: NDArray) -> None:
    if len(points_px) >= 2:
        _paint(frame, _segment_samples(points_px[:-1], points_px[1:]), rgb)
    else:
        _paint(frame, points_px, rgb)


def _disc_offsets(radius_px: float, filled: bool) -> NDArray[np.float64]:
    """``(M, 2)`` pixel offsets of a disc (or a one-pixel ring) of ``radius_px``."""
    r = max(float(radius_px), MIN_DISC_RADIUS_PX)
    k = int(np.ceil(r))
    dy, dx = np.mgrid[-k : k + 1, -k : k + 1]
    d = np.hypot(dx, dy)
    keep = d <= r if filled else (d <= r) & (d > r - 1.0)
    return np.column_stack([dx[keep], dy[keep]]).astype(float)


def _heading_tick(canvas: Canvas, pose: NDArray[np.float64], length_m: float) -> NDArray:
    """Pixels of a line from the pose's position ``length_m`` along its heading."""
    tip = pose[:2] + length_m * np.array([np.cos(pose[2]), np.sin(pose[2])])
    return _segment_samples(canvas.to_pixels(pose[:2]), canvas.to_pixels(tip))
