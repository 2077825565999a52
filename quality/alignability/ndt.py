"""2D NDT: cell Gaussians, D2D-NDT registration and the pose covariance it implies.

The normal distributions transform summarises points by a Gaussian (mean, covariance)
per grid cell. D2D-NDT (Stoyanov et al., IJRR 2012) registers a moving NDT (the scan's,
in the sensor frame) to a fixed one (the map's) by minimising, over the pose
``x = (t, theta)``,

    f(x) = sum_ij -d1 exp(-d2/2 m_ij^T (R C_i R^T + C_j)^-1 m_ij),  m_ij = R mu_i + t - mu_j,

over each moving cell ``i`` and its ``n_neighbours`` nearest fixed cells ``j``, with
Newton's method on the analytic gradient and Hessian, coarse to fine over several
resolutions (defaults of perception_oru's ``NDTMatcherD2D``: resolutions 2, 1, 0.5 m,
d1 = 1, d2 = 0.05, 30 iterations, steps below 1 % of the resolution stop). A backtracking
(Armijo) line search stands in for More-Thuente, and each step is capped at one cell of
translation and :data:`quality.alignability.ndt_kernels.MAX_TURN_STEP_RAD` of rotation: in a
nearly flat direction (a corridor's axis) the Newton step is otherwise huge and lands in
another basin. The numba kernels are in :mod:`quality.alignability.ndt_kernels`.

The pose covariance is Censi's sandwich ``H^-1 (J_z Sigma_z J_z^T) H^-1`` at the solution,
with ``J_z`` the derivative of the gradient with respect to every cell mean (moving and
fixed; a fixed cell matched by several moving cells accumulates them), as
perception_oru's ``NDTMatcherD2D::covariance``. There, every mean has the same noise
``sigma_s = 0.03 m``; with that alone the sandwich of a linear-Gaussian problem is
``~sigma_s^2 / N`` in every direction and cannot see a corridor. We add the cell's own
spread: a cell's mean along a wall sits wherever the cell boundaries cut the wall, so
it is uncertain by about the cell's extent along the wall, and by the point noise across
it. ``Sigma_z = sigma_s^2 I + cell_spread_weight * C`` (weight 0 gives perception_oru's).

A weak prior (std :data:`quality.alignability.metrics.STD_CAP_M` per coordinate, as a
measurement with its own curvature and noise) keeps the inverse finite: a direction no
cell constrains reads as the cap, never infinity or NaN.

Frames: the map NDT lives in the occupancy grid's frame (origin at the grid's lower-left
corner); poses in and out are world poses; covariances are over the grid frame's
``(x, y, theta)``, whose scalar metrics equal the world frame's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, ValidationInfo, field_validator

from quality.alignability.metrics import MetricConfig
from quality.alignability.ndt_kernels import (
    MAX_NEIGHBOURS,
    covariance_kernel,
    objective_kernel,
    register_kernel,
)
from worlds.config import (
    Integer,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    Probability,
    stage,
)
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.se2 import as_poses, compose, inverse

# The prior's curvature, as a fraction of one cell pair's curvature ``d1 d2 / res^2``: far
# below anything a real match gives, so it only matters where nothing else constrains.
PRIOR_CURVATURE_FRACTION = 1e-6


@stage("ndt")
class NDTConfig:
    """D2D-NDT parameters; defaults follow perception_oru's ``NDTMatcherD2D``.

    Args:
        resolutions_m: Cell sizes, coarse to fine (m). The covariance uses the last.
        d1: Scale of the D2D score (``lfd1``).
        d2: Width of the D2D score (``lfd2``).
        n_neighbours: Fixed cells matched to each moving cell, nearest by mean.
        max_iterations: Newton iterations per resolution (``ITR_MAX``).
        step_tolerance: Stop when a step is shorter than this times the resolution
            (``DELTA_SCORE``); the heading counts in radians times 1 m.
        min_points: Fewest points for a cell to get a Gaussian.
        min_eigen_ratio: Smaller covariance eigenvalue floor, relative to the larger: a
            cell of points on a line is a thin, not a singular, Gaussian.
        min_std_m: Absolute floor of a cell's std in every direction (m).
        mean_std_m: Noise std of every cell mean in the covariance sandwich
            (perception_oru's ``sigma_s``).
        cell_spread_weight: Weight of each cell's own covariance in its mean's noise
            (0 reproduces perception_oru).
    """

    resolutions_m: Annotated[tuple[PositiveFloat, ...], Field(min_length=1)] = (2.0, 1.0, 0.5)
    d1: PositiveFloat = 1.0
    d2: PositiveFloat = 0.05
    n_neighbours: Annotated[Integer, Field(ge=1, le=MAX_NEIGHBOURS)] = 2
    max_iterations: NonNegativeInt = 30
    step_tolerance: PositiveFloat = 0.01
    min_points: Annotated[Integer, Field(ge=2)] = 3
    min_eigen_ratio: Probability = 0.01
    min_std_m: PositiveFloat = 0.005
    mean_std_m: NonNegativeFloat = 0.03
    cell_spread_weight: NonNegativeFloat = 1.0

    @field_validator("cell_spread_weight")
    @classmethod
    def _some_mean_noise(cls, value: float, info: ValidationInfo) -> float:
        if value == 0.0 and info.data.get("mean_std_m") == 0.0:
            raise ValueError(
                "cell means without noise give a zero covariance: make mean_std_m or "
                "cell_spread_weight positive"
            )
        return value


@dataclass(frozen=True, eq=False)
class NDTGrid:
    """One resolution of an NDT: a Gaussian per cell with enough points.

    Args:
        means: ``(H, W, 2)`` cell means in the NDT's frame (m); zero where invalid.
        covs: ``(H, W, 3)`` regularised covariances as ``(xx, xy, yy)`` (m^2).
        valid: ``(H, W)`` cells holding a Gaussian.
        resolution_m: Cell side (m).
        offset_m: ``(2,)`` corner of cell ``(0, 0)`` in the NDT's frame (m).
    """

    means: NDArray[np.float64]
    covs: NDArray[np.float64]
    valid: NDArray[np.bool_]
    resolution_m: float
    offset_m: NDArray[np.float64]

    @property
    def n_cells(self) -> int:
        return int(self.valid.sum())


@dataclass(frozen=True, eq=False)
class MapNDT:
    """The map as a multi-resolution NDT in the occupancy grid's frame.

    Args:
        levels: One :class:`NDTGrid` per resolution, coarse to fine.
        origin: ``(3,)`` world pose of the frame (the grid's origin).
    """

    levels: tuple[NDTGrid, ...]
    origin: NDArray[np.float64]

    @classmethod
    def from_grid(cls, grid: OccupancyGrid, config: NDTConfig) -> MapNDT:
        """Cell Gaussians of the map's surfaces at every configured resolution.

        Raises:
            InputError: The grid has no occupied cell (nothing to register to).
        """
        pts = surface_points(grid)
        if len(pts) == 0:
            raise InputError(
                "the map has no occupied cells, so it has no NDT",
                field="grid",
                hint="use a map with walls or obstacles",
            )
        h, w = grid.shape
        extent = np.array([w, h]) * grid.resolution_m
        levels = tuple(
            ndt_from_points(pts, r, config, np.zeros(2), extent) for r in config.resolutions_m
        )
        return cls(levels, grid.origin.copy())


def surface_points(grid: OccupancyGrid) -> NDArray[np.float64]:
    """Midpoints of the faces between occupied and non-occupied cells, grid frame.

    These are the points a ray caster's hits lie on, so a scan cast from the grid and
    the map's NDT sample the same surfaces. Returns ``(M, 2)`` metres.
    """
    occ = np.pad(grid.occupied, 1, constant_values=False)
    res = grid.resolution_m
    out = []
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        neighbour = np.roll(occ, (-dy, -dx), axis=(0, 1))
        iy, ix = np.nonzero(occ & ~neighbour)
        iy, ix = iy - 1, ix - 1
        keep = (ix + dx >= 0) & (ix + dx < grid.shape[1]) & (iy + dy >= 0)
        keep &= iy + dy < grid.shape[0]
        cx = (ix[keep] + 0.5 + 0.5 * dx) * res
        cy = (iy[keep] + 0.5 + 0.5 * dy) * res
        out.append(np.stack([cx, cy], axis=-1))
    return np.concatenate(out)


def _cell_gaussians(
    local: NDArray[np.float64], inverse_idx: NDArray[np.int64], n_keys: int, config: NDTConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Means, regularised ``(xx, xy, yy)`` covariances and counts of binned points.

    ``local`` are the points relative to their cell's centre (better conditioned sums).
    """
    n = np.bincount(inverse_idx, minlength=n_keys).astype(float)
    sx = np.bincount(inverse_idx, local[:, 0], n_keys)
    sy = np.bincount(inverse_idx, local[:, 1], n_keys)
    sxx = np.bincount(inverse_idx, local[:, 0] ** 2, n_keys)
    sxy = np.bincount(inverse_idx, local[:, 0] * local[:, 1], n_keys)
    syy = np.bincount(inverse_idx, local[:, 1] ** 2, n_keys)
    nn = np.maximum(n, 1.0)
    mx, my = sx / nn, sy / nn
    dof = np.maximum(n - 1.0, 1.0)
    cxx = (sxx - n * mx**2) / dof
    cxy = (sxy - n * mx * my) / dof
    cyy = (syy - n * my**2) / dof
    return np.stack([mx, my], -1), regularise_covariances(cxx, cxy, cyy, config), n.astype(int)


def regularise_covariances(
    cxx: NDArray[np.float64], cxy: NDArray[np.float64], cyy: NDArray[np.float64], config: NDTConfig
) -> NDArray[np.float64]:
    """Floor the eigenvalues of 2x2 covariances; returns ``(..., 3)`` as ``(xx, xy, yy)``.

    The smaller eigenvalue becomes at least ``min_eigen_ratio`` times the larger, and
    both at least ``min_std_m^2``.
    """
    half_gap = np.sqrt(0.25 * (cxx - cyy) ** 2 + cxy**2)
    mid = 0.5 * (cxx + cyy)
    floor = config.min_std_m**2
    lam1 = np.maximum(mid + half_gap, floor)
    lam2 = np.maximum(np.maximum(mid - half_gap, config.min_eigen_ratio * lam1), floor)
    # Eigenvector of lam1: angle of the principal axis.
    phi = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    c, s = np.cos(phi), np.sin(phi)
    return np.stack(
        [lam1 * c**2 + lam2 * s**2, (lam1 - lam2) * c * s, lam1 * s**2 + lam2 * c**2], axis=-1
    )


def ndt_from_points(
    points: ArrayLike,
    resolution_m: float,
    config: NDTConfig,
    offset_m: ArrayLike,
    extent_m: ArrayLike,
) -> NDTGrid:
    """An NDT grid over ``[offset, offset + extent]`` from points in the same frame.

    Args:
        points: ``(N, 2)`` points (m); those outside the extent are dropped.
        resolution_m: Cell side (m).
        config: Minimum points and covariance floors.
        offset_m: ``(2,)`` lower-left corner of the grid (m).
        extent_m: ``(2,)`` width and height to cover (m).
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    off = np.asarray(offset_m, dtype=float)
    w, h = np.maximum(np.ceil(np.asarray(extent_m, dtype=float) / resolution_m), 1).astype(int)
    ij = np.floor((p - off) / resolution_m).astype(np.int64)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    p, ij = p[inside], ij[inside]
    flat = ij[:, 1] * w + ij[:, 0]
    local = p - off - (ij + 0.5) * resolution_m
    mean_local, covs, n = _cell_gaussians(local, flat, w * h, config)
    iy, ix = np.divmod(np.arange(w * h), w)
    centres = off + (np.stack([ix, iy], -1) + 0.5) * resolution_m
    valid = n >= config.min_points
    means = np.where(valid[:, None], mean_local + centres, 0.0)
    return NDTGrid(
        means.reshape(h, w, 2),
        covs.reshape(h, w, 3),
        valid.reshape(h, w),
        float(resolution_m),
        off,
    )


@dataclass(frozen=True, eq=False)
class ScanCells:
    """Moving NDTs of ``P`` scans at one resolution, packed pose after pose.

    Args:
        start: ``(P + 1,)`` cells of pose ``p`` are ``start[p]:start[p + 1]``.
        means: ``(N, 2)`` cell means in each scan's sensor frame (m).
        covs: ``(N, 3)`` regularised covariances ``(xx, xy, yy)`` (m^2).
    """

    start: NDArray[np.int64]
    means: NDArray[np.float64]
    covs: NDArray[np.float64]


def scan_cells(points_sensor: ArrayLike, resolution_m: float, config: NDTConfig) -> ScanCells:
    """Bin each scan's end points into sensor-frame cells and fit a Gaussian per cell.

    Args:
        points_sensor: ``(P, B, 2)`` end points in the sensor frame (m); rows with a
            non-finite coordinate (no return) are skipped.
        resolution_m: Cell side (m); cells are aligned with the sensor's origin.
        config: Minimum points and covariance floors.
    """
    pts = np.asarray(points_sensor, dtype=float)
    n_poses = pts.shape[0]
    pts = pts.reshape(n_poses, -1, 2)
    ok = np.isfinite(pts).all(axis=-1)
    pose_idx = np.broadcast_to(np.arange(n_poses)[:, None], ok.shape)[ok]
    p = pts[ok]
    if len(p) == 0:
        return ScanCells(np.zeros(n_poses + 1, np.int64), np.zeros((0, 2)), np.zeros((0, 3)))
    ij = np.floor(p / resolution_m).astype(np.int64)
    k = int(np.abs(ij).max()) + 1
    side = 2 * k
    key = (pose_idx * side + ij[:, 1] + k) * side + ij[:, 0] + k
    keys, inverse_idx = np.unique(key, return_inverse=True)
    local = p - (ij + 0.5) * resolution_m
    mean_local, covs, n = _cell_gaussians(local, inverse_idx, len(keys), config)
    cell_x = keys % side - k
    cell_y = (keys // side) % side - k
    centres = (np.stack([cell_x, cell_y], -1) + 0.5) * resolution_m
    keep = n >= config.min_points
    owner = keys // (side * side)
    counts = np.bincount(owner[keep], minlength=n_poses)
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return ScanCells(start, (mean_local + centres)[keep], covs[keep])


# --- the public API ------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Registration:
    """D2D registrations of ``P`` scans.

    Args:
        poses: ``(P, 3)`` registered world poses.
        covariances: ``(P, 3, 3)`` sandwich covariances over ``(x, y, theta)``.
        iterations: ``(P,)`` Newton iterations summed over the resolutions.
        converged: ``(P,)`` every resolution stopped on a short step (or had nothing to do).
    """

    poses: NDArray[np.float64]
    covariances: NDArray[np.float64]
    iterations: NDArray[np.int64]
    converged: NDArray[np.bool_]


def _level_args(level: NDTGrid) -> tuple:
    return (level.means, level.covs, level.valid, level.resolution_m, *level.offset_m)


def register(
    map_ndt: MapNDT,
    points_sensor: ArrayLike,
    init_poses: ArrayLike,
    config: NDTConfig,
    metric_config: MetricConfig | None = None,
) -> Registration:
    """Register scans to the map by D2D-NDT, coarse to fine, and estimate covariances.

    Args:
        map_ndt: The map (:meth:`MapNDT.from_grid` with the same ``config``).
        points_sensor: ``(P, B, 2)`` (or ``(B, 2)`` for one scan) end points in the
            sensor frame (m); non-finite rows are no-returns.
        init_poses: ``(P, 3)`` (or ``(3,)``) initial world poses of the sensor.
        config: Registration parameters.
        metric_config: The caps of the weak prior (default :class:`MetricConfig`).

    Returns:
        The registrations (arrays with a leading ``P`` axis, also for one scan).
    """
    pts = np.asarray(points_sensor, dtype=float)
    if pts.ndim == 2:
        pts = pts[None]
    try:
        init = as_poses(init_poses).reshape(-1, 3)
    except ValueError as exc:
        raise InputError(str(exc), field="init_poses") from None
    if pts.ndim != 3 or pts.shape[-1] != 2 or len(pts) != len(init):
        raise InputError(
            f"need (P, B, 2) points for P = {len(init)} poses, got {pts.shape}",
            field="points_sensor",
        )
    if len(map_ndt.levels) != len(config.resolutions_m):
        raise InputError(
            "the map NDT was built with other resolutions than the config's",
            field="ndt.resolutions_m",
            hint="build the MapNDT with the same NDTConfig",
        )
    x = compose(inverse(map_ndt.origin), init)
    iterations = np.zeros(len(init), np.int64)
    converged = np.ones(len(init), bool)
    cells = None
    for level in map_ndt.levels:
        cells = scan_cells(pts, level.resolution_m, config)
        x, it, conv = register_kernel(
            cells.start, cells.means, cells.covs, x, *_level_args(level),
            config.d1, config.d2, config.n_neighbours, config.max_iterations,
            config.step_tolerance * level.resolution_m,
        )  # fmt: skip
        iterations += it
        converged &= conv
    cov = _sandwich(map_ndt.levels[-1], cells, x, config, metric_config or MetricConfig())
    return Registration(compose(map_ndt.origin, x), cov, iterations, converged)


def covariance_at(
    map_ndt: MapNDT,
    points_sensor: ArrayLike,
    poses_world: ArrayLike,
    config: NDTConfig,
    metric_config: MetricConfig | None = None,
) -> NDArray[np.float64]:
    """Sandwich covariances ``(P, 3, 3)`` of scans at given poses, without registering.

    What an alignability map needs: its scans are cast from the map at the pose, so
    the pose is where the objective's curvature matters.
    """
    pts = np.asarray(points_sensor, dtype=float)
    try:
        poses = as_poses(poses_world).reshape(-1, 3)
    except ValueError as exc:
        raise InputError(str(exc), field="poses") from None
    level = map_ndt.levels[-1]
    cells = scan_cells(pts.reshape(len(poses), -1, 2), level.resolution_m, config)
    x = compose(inverse(map_ndt.origin), poses)
    return _sandwich(level, cells, x, config, metric_config or MetricConfig())


def _sandwich(
    level: NDTGrid,
    cells: ScanCells,
    poses_frame: NDArray[np.float64],
    config: NDTConfig,
    metric_config: MetricConfig,
) -> NDArray[np.float64]:
    curv = PRIOR_CURVATURE_FRACTION * config.d1 * config.d2 / level.resolution_m**2
    prior_var = np.array(
        [metric_config.std_cap_m**2, metric_config.std_cap_m**2, metric_config.yaw_std_cap_rad**2]
    )
    # The heading's curvature is scaled as a translation's at a lever arm of 1 m.
    prior_curv = np.full(3, curv)
    return covariance_kernel(
        cells.start, cells.means, cells.covs, np.ascontiguousarray(poses_frame),
        *_level_args(level), config.d1, config.d2, config.n_neighbours,
        config.mean_std_m**2, config.cell_spread_weight, prior_curv, prior_var,
    )  # fmt: skip


def d2d_objective(
    level: NDTGrid, cells: ScanCells, pose_index: int, pose_frame: ArrayLike, config: NDTConfig
) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """The D2D score, its gradient ``(3,)`` and Hessian ``(3, 3)`` for one scan.

    Args:
        level: The fixed NDT.
        cells: Moving NDTs; scan ``pose_index`` is evaluated.
        pose_index: Which scan.
        pose_frame: ``(3,)`` sensor pose in the fixed NDT's frame.
        config: ``d1``, ``d2`` and ``n_neighbours``.
    """
    lo, hi = int(cells.start[pose_index]), int(cells.start[pose_index + 1])
    return objective_kernel(
        np.asarray(pose_frame, dtype=float).reshape(3), cells.means, cells.covs, lo, hi,
        *_level_args(level), config.d1, config.d2, config.n_neighbours,
    )  # fmt: skip
