"""Per-pose alignability metrics from scans against a map, vectorised over poses and beams.

Every metric reads a batch of scans as ``(P, B)`` arrays: ``P`` poses, ``B`` beams. The
scans may be expected ones (ray cast from the map, as alignability maps do) or measured
ones placed at an estimated pose; :func:`scan_geometry` turns either into end points,
beam directions and map normals, and the metrics are plain functions of those arrays.

Normals come from the map, not from the scan: the normal at an end point is the
gradient of the map's signed distance field (smoothed over a couple of cells), sampled
bilinearly at the end point. In simulation the map is exact, so its normals are the
true surface normals; they need no neighbouring end points (a far wall hit by two beams
still gets its normal) and they do not depend on the beam density, which a local PCA of
neighbouring end points does. The smoothing turns the staircase of a rasterised
rotated wall into that wall's direction. The same field gives each end point's distance
to mapped structure, which decides whether a beam "hits the map" (:func:`overlap`).

Frames: poses and normals are in the world frame; ``(x, y, yaw)`` covariances and Fisher
information are over world ``x``, ``y`` (m) and heading (rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field
from scipy.ndimage import distance_transform_edt, gaussian_filter, map_coordinates

from worlds.config import Integer, NonNegativeFloat, PositiveFloat, Real, stage
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.se2 import as_poses

# A direction no measurement constrains reads as this position std (m): far above any
# localisation error that matters, so cost maps saturate long before it.
STD_CAP_M = 10.0
# ... and this heading std (rad): a heading known to no better than a half turn.
YAW_STD_CAP_RAD = math.pi
# Below this gradient norm of the smoothed signed distance field (m/m; 1 on a clean
# wall) an end point has no usable normal: inside a thin feature, or between two walls.
MIN_NORMAL_GRADIENT = 0.2


@stage("alignability.metrics")
class MetricConfig:
    """Parameters of the per-pose metrics.

    Args:
        overlap_tolerance_m: A beam hits mapped structure when its end point lies within
            this distance of an occupied cell's boundary (Nobili's overlap, in 2D).
        min_normals: Fewest hit normals for a Nobili alpha; with fewer it is 0 (AICP
            returns 0 without matched normals).
        max_incidence_rad: Beams meeting the surface at a larger incidence angle (from
            the normal) are left out of the Cramér-Rao bound: grazing rays would
            otherwise get the weight ``1 / cos^2(beta)`` of a nearly singular Jacobian.
        range_std_m: Range noise std of the Cramér-Rao bound (m); ``None`` takes the
            lidar's ``range_noise_std_m``.
        normal_smoothing_cells: Gaussian smoothing of the signed distance field before
            its gradient is taken, in map cells.
        std_cap_m: Position std reported for a direction no beam constrains (m).
        yaw_std_cap_rad: Heading std reported when no beam constrains the heading (rad).
    """

    overlap_tolerance_m: PositiveFloat = 0.2
    min_normals: Annotated[Integer, Field(ge=2)] = 10
    max_incidence_rad: Annotated[Real, Field(gt=0.0, lt=math.pi / 2.0)] = math.radians(80.0)
    range_std_m: PositiveFloat | None = None
    normal_smoothing_cells: NonNegativeFloat = 2.0
    std_cap_m: PositiveFloat = STD_CAP_M
    yaw_std_cap_rad: PositiveFloat = YAW_STD_CAP_RAD

    def prior_information(self) -> NDArray[np.float64]:
        """``(3, 3)`` information of a weak prior whose stds are the caps.

        Added to any information matrix before inverting it, it keeps the inverse finite:
        a direction without measurements then reads as the cap instead of infinity.
        """
        return np.diag([self.std_cap_m**-2, self.std_cap_m**-2, self.yaw_std_cap_rad**-2])


@dataclass(frozen=True, eq=False)
class NormalField:
    """Map normals and distances to structure, from a smoothed signed distance field.

    Args:
        sdf_m: ``(H, W)`` signed distance of each cell centre to the nearest boundary of
            an occupied cell (m), positive in free and unknown space, negative inside
            occupied cells, smoothed; ``inf`` everywhere for a map without structure.
        gradient: ``(H, W, 2)`` gradient of ``sdf_m`` along the grid's x and y (m/m).
        resolution_m: Cell side (m).
        origin: ``(3,)`` world pose of the grid's lower-left corner.
    """

    sdf_m: NDArray[np.float64]
    gradient: NDArray[np.float64]
    resolution_m: float
    origin: NDArray[np.float64]

    @classmethod
    def from_grid(cls, grid: OccupancyGrid, smoothing_cells: float = 2.0) -> NormalField:
        """Build the field of an occupancy grid; only OCCUPIED cells are structure."""
        occ = grid.occupied
        res = grid.resolution_m
        if not occ.any():
            sdf = np.full(grid.shape, np.inf)
            grad = np.zeros((*grid.shape, 2))
        else:
            # Centre-to-centre distances, moved by half a cell onto the cell boundaries.
            outside = distance_transform_edt(~occ) - 0.5
            inside = distance_transform_edt(occ) - 0.5 if (~occ).any() else np.full(occ.shape, 0.5)
            sdf = np.where(occ, -inside, outside) * res
            if smoothing_cells > 0.0:
                sdf = gaussian_filter(sdf, smoothing_cells, mode="nearest")
            gy, gx = np.gradient(sdf, res)
            grad = np.stack([gx, gy], axis=-1)
        for a in (sdf, grad):
            a.setflags(write=False)
        return cls(sdf, grad, res, grid.origin.copy())

    def sample(
        self, points_world: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Normals, distances to structure and normal validity at world points.

        Args:
            points_world: ``(..., 2)`` points (m); non-finite points are allowed and come
                back invalid.

        Returns:
            ``normals`` ``(..., 2)`` unit vectors in the world frame pointing from the
            structure into free space (zero where invalid); ``distance_m`` ``(...)``
            absolute signed distance (``inf`` for non-finite points); ``valid`` ``(...)``
            where the normal is usable.
        """
        p = np.asarray(points_world, dtype=float)
        finite = np.isfinite(p).all(axis=-1)
        c, s = math.cos(self.origin[2]), math.sin(self.origin[2])
        dx = np.where(finite, p[..., 0], 0.0) - self.origin[0]
        dy = np.where(finite, p[..., 1], 0.0) - self.origin[1]
        # Grid-frame coordinates in cells, measured from the first cell's centre.
        u = (c * dx + s * dy) / self.resolution_m - 0.5
        v = (-s * dx + c * dy) / self.resolution_m - 0.5
        coords = np.stack([v.reshape(-1), u.reshape(-1)])
        if np.isinf(self.sdf_m).all():
            dist = np.full(u.shape, np.inf)
            g = np.zeros((*u.shape, 2))
        else:
            dist = np.abs(map_coordinates(self.sdf_m, coords, order=1, mode="nearest"))
            dist = dist.reshape(u.shape)
            g = np.stack(
                [
                    map_coordinates(self.gradient[..., k], coords, order=1, mode="nearest")
                    for k in range(2)
                ],
                axis=-1,
            ).reshape(*u.shape, 2)
        norm = np.hypot(g[..., 0], g[..., 1])
        valid = finite & (norm >= MIN_NORMAL_GRADIENT)
        safe = np.where(valid, norm, 1.0)
        gx, gy = g[..., 0] / safe, g[..., 1] / safe
        normals = np.stack([c * gx - s * gy, s * gx + c * gy], axis=-1)
        normals = np.where(valid[..., None], normals, 0.0)
        return normals, np.where(finite, dist, np.inf), valid


@dataclass(frozen=True, eq=False)
class ScanGeometry:
    """A batch of scans with what the metrics need, all ``(P, B)`` leading axes.

    Args:
        ranges_m: ``(P, B)`` ranges; non-finite for no return.
        directions: ``(P, B, 2)`` unit beam directions in the world frame.
        normals: ``(P, B, 2)`` unit map normals at the end points (zero where invalid).
        on_map: ``(P, B)`` beams with a return within the overlap tolerance of structure.
        has_normal: ``(P, B)`` beams on the map with a usable normal.
    """

    ranges_m: NDArray[np.float64]
    directions: NDArray[np.float64]
    normals: NDArray[np.float64]
    on_map: NDArray[np.bool_]
    has_normal: NDArray[np.bool_]

    @property
    def n_poses(self) -> int:
        return self.ranges_m.shape[0]


def scan_geometry(
    normal_field: NormalField,
    poses_world: ArrayLike,
    ranges_m: ArrayLike,
    angles_rad: ArrayLike,
    config: MetricConfig,
) -> ScanGeometry:
    """End points, beam directions and map normals of a batch of scans.

    Args:
        normal_field: The map's normal field.
        poses_world: ``(P, 3)`` sensor poses in the world frame.
        ranges_m: ``(P, B)`` ranges (m); ``inf`` or ``nan`` for no return.
        angles_rad: ``(B,)`` beam angles in the sensor frame.
        config: Overlap tolerance.

    Returns:
        The geometry; beams whose end point is farther than ``overlap_tolerance_m``
        from structure are not on the map (for expected scans every return is).
    """
    try:
        poses = as_poses(poses_world).reshape(-1, 3)
    except ValueError as exc:
        raise InputError(str(exc), field="poses") from None
    angles = np.asarray(angles_rad, dtype=float).reshape(-1)
    r = np.asarray(ranges_m, dtype=float).reshape(len(poses), angles.size)
    heading = poses[:, 2:3] + angles[None, :]
    d = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    ret = np.isfinite(r)
    r_safe = np.where(ret, r, 0.0)
    ends = poses[:, None, :2] + r_safe[..., None] * d
    ends = np.where(ret[..., None], ends, np.nan)
    normals, dist, valid = normal_field.sample(ends)
    on_map = ret & (dist <= config.overlap_tolerance_m)
    return ScanGeometry(r, d, normals, on_map, on_map & valid)


def overlap(geometry: ScanGeometry) -> NDArray[np.float64]:
    """Fraction of beams hitting mapped structure, ``(P,)`` in [0, 1]; 0 for a scan of no beams."""
    n = geometry.on_map.shape[1]
    if n == 0:
        return np.zeros(geometry.n_poses)
    return geometry.on_map.mean(axis=1)


def normal_scatter(geometry: ScanGeometry) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Nobili's normal scatter matrix ``(1/N) sum n n^T`` per pose.

    Returns:
        ``(P, 2, 2)`` matrices (trace 1; zero without normals) and ``(P,)`` normal counts.
    """
    w = geometry.has_normal.astype(float)
    n = geometry.normals
    count = geometry.has_normal.sum(axis=1)
    scatter = np.einsum("pb,pbi,pbj->pij", w, n, n) / np.maximum(count, 1)[:, None, None]
    return scatter, count


def nobili_alpha(geometry: ScanGeometry, config: MetricConfig) -> NDArray[np.float64]:
    """Nobili's alignability in 2D: ``lambda_min / lambda_max`` of the normal scatter.

    The scatter matrix is sign-invariant, so mirroring each normal (as AICP does in 3D)
    is unnecessary. Its eigenvalues come in closed form.

    Returns:
        ``(P,)`` in [0, 1]: 0 in a corridor or before a single wall, 1 where the normals
        span every direction evenly; 0 with fewer than ``min_normals`` normals.
    """
    scatter, count = normal_scatter(geometry)
    a, b, c = scatter[:, 0, 0], scatter[:, 0, 1], scatter[:, 1, 1]
    half_gap = np.sqrt(0.25 * (a - c) ** 2 + b**2)
    mid = 0.5 * (a + c)
    lam_max = mid + half_gap
    lam_min = np.maximum(mid - half_gap, 0.0)
    alpha = np.where(lam_max > 0.0, lam_min / np.where(lam_max > 0.0, lam_max, 1.0), 0.0)
    return np.where(count >= config.min_normals, np.clip(alpha, 0.0, 1.0), 0.0)


def fisher_information(
    geometry: ScanGeometry, range_std_m: float, config: MetricConfig
) -> NDArray[np.float64]:
    """Censi's Fisher information of range-finder localisation, ``(P, 3, 3)``.

    Beam ``b`` with direction ``d``, range ``r`` and map normal ``n`` has the range
    Jacobian ``j = [n_x, n_y, r n.d_perp] / (n.d)`` with respect to the pose
    ``(x, y, yaw)`` (``d_perp`` is ``d`` turned by +90 degrees): Censi's
    ``[cos a / cos b, sin a / cos b, r tan b]`` written in the world frame. The
    information is ``sum j j^T / sigma^2`` over the beams on the map with a normal and
    an incidence angle below ``max_incidence_rad``.

    Args:
        geometry: The scans.
        range_std_m: Range noise std (m), > 0.
        config: Incidence limit.
    """
    d, n = geometry.directions, geometry.normals
    cos_inc = np.einsum("pbi,pbi->pb", n, d)
    use = geometry.has_normal & (np.abs(cos_inc) >= math.cos(config.max_incidence_rad))
    safe_cos = np.where(use, cos_inc, 1.0)
    r = np.where(use, geometry.ranges_m, 0.0)
    lever = r * (n[..., 1] * d[..., 0] - n[..., 0] * d[..., 1])
    j = np.stack([n[..., 0], n[..., 1], lever], axis=-1) / safe_cos[..., None]
    j = np.where(use[..., None], j, 0.0)
    return np.einsum("pbi,pbj->pij", j, j) / range_std_m**2


@dataclass(frozen=True)
class CovarianceMetrics:
    """Scalar summaries of ``(P, 3, 3)`` pose covariances over ``(x, y, yaw)``.

    Args:
        trace_m2: ``(P,)`` trace of the 2x2 translation block (m^2), after marginalising
            the heading (the block of the covariance, not of the information).
        pos_std_m: ``(P,)`` ``sqrt(lambda_max)`` of the translation block: the position
            std in the worst direction (m).
        yaw_std_rad: ``(P,)`` heading std (rad).
        logdet: ``(P,)`` log-determinant of the full 3x3 covariance (D-optimality).
    """

    trace_m2: NDArray[np.float64]
    pos_std_m: NDArray[np.float64]
    yaw_std_rad: NDArray[np.float64]
    logdet: NDArray[np.float64]


def covariance_metrics(cov: ArrayLike, config: MetricConfig) -> CovarianceMetrics:
    """Scalar metrics of pose covariances, clipped at the configured caps.

    Args:
        cov: ``(P, 3, 3)`` symmetric positive semi-definite covariances (m^2, rad^2).
        config: The caps.
    """
    s = np.asarray(cov, dtype=float).reshape(-1, 3, 3)
    cap, yaw_cap = config.std_cap_m, config.yaw_std_cap_rad
    a, b, c = s[:, 0, 0], s[:, 0, 1], s[:, 1, 1]
    lam_max = 0.5 * (a + c) + np.sqrt(0.25 * (a - c) ** 2 + b**2)
    trace = np.clip(a + c, 0.0, 2.0 * cap**2)
    pos_std = np.sqrt(np.clip(lam_max, 0.0, cap**2))
    yaw_std = np.sqrt(np.clip(s[:, 2, 2], 0.0, yaw_cap**2))
    sign, logdet = np.linalg.slogdet(s)
    worst = math.log(cap**4 * yaw_cap**2)
    logdet = np.where(sign > 0, np.minimum(logdet, worst), worst)
    return CovarianceMetrics(trace, pos_std, yaw_std, logdet)


def cramer_rao_covariance(
    geometry: ScanGeometry, range_std_m: float, config: MetricConfig
) -> NDArray[np.float64]:
    """Cramér-Rao bound ``(I + I_prior)^-1`` of the pose, ``(P, 3, 3)``.

    ``I_prior`` is the weak prior of :meth:`MetricConfig.prior_information`, so a
    direction no beam constrains (along a single straight wall; the heading at the
    centre of a round room) reads as the cap instead of infinity.
    """
    info = fisher_information(geometry, range_std_m, config) + config.prior_information()
    return np.linalg.inv(info)


def resolve_range_std(spec_noise_std_m: float, config: MetricConfig) -> float:
    """The range std of the Cramér-Rao bound: the config's, else the lidar's.

    Raises:
        InputError: Neither is positive (a noise-free lidar has an unbounded Fisher
            information).
    """
    sigma = config.range_std_m if config.range_std_m is not None else spec_noise_std_m
    if not sigma > 0.0:
        raise InputError(
            "the lidar is noise-free, so the Cramér-Rao bound is zero",
            field="alignability.range_std_m",
            hint="set range_std_m, or give the lidar a range_noise_std_m > 0",
        )
    return float(sigma)
