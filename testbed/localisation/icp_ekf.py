"""Scan-to-map point-to-line ICP fused with odometry in an extended Kalman filter.

A localiser of another family than MCL: one Gaussian over the pose instead of particles.

- Prediction: the odometry increment between two updates is composed onto the state; its
  noise is the odometry motion model's (Thrun et al. table 5.6, MCL's ``alpha1..4``),
  linearised (table 7.3 in odometry form).
- Correction: the scan is registered to the map from the predicted pose by point-to-line
  ICP against the map's signed distance field (:func:`register_scan`): each end point's
  residual is the interpolated distance to the nearest wall face and its gradient the
  face's normal, which is point-to-line ICP with the correspondence search done once, in
  the distance transform (as Cartographer's Ceres scan matcher and the likelihood-field
  model do). Gauss-Newton with Huber weights; end points farther than ``max_dist_m``
  from any wall (unmapped obstacles, clutter) are dropped. The registered pose is a direct
  measurement of the state with covariance ``point_std_m^2 H^-1`` (the Gauss-Newton
  Hessian ``H = J^T W J``, Censi's approximation for a least-squares minimum) times
  ``cov_scale``: the beams are not independent. A direction no wall constrains (along a
  featureless corridor) gets a variance near :data:`UNCONSTRAINED_VAR` and the filter
  follows odometry there.
- An innovation beyond the chi-square gate (a registration that slid into another basin)
  is dropped and the filter coasts on odometry.

The filter is ``filterpy``'s :class:`~filterpy.kalman.ExtendedKalmanFilter` with the state
prediction overridden for the SE(2) composition and the heading residual wrapped. Like
nav2 AMCL it only updates after the odometry moved ``update_min_d`` or turned
``update_min_a``. It is a tracker: it cannot localise globally and does not recover once
the truth leaves its gate (MCL's particles may). Frames: state and estimate in the map
(world) frame, odometry poses in the odometry frame, scan points in the sensor frame
(taken to the base frame through ``lidar.mount`` before registration); m, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import distance_transform_edt

from testbed.sim.motion import OdometryNoise, odometry_increment
from worlds.config import Count, NonNegativeFloat, PositiveFloat, stage
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec, Scan
from worlds.se2 import as_poses, compose, inverse, relative, wrap_scalar

# Regularisation of the Gauss-Newton Hessian (per unit of its trace): keeps a degenerate
# direction solvable; its variance then reads about point_std^2 / (this * trace).
HESSIAN_DAMPING = 1e-6
# Variance reported for a direction nothing constrains (m^2 or rad^2).
UNCONSTRAINED_VAR = 1e4
# The measurement is the pose itself.
_H = np.eye(3)


@stage("icp_ekf")
class IcpEkfConfig:
    """Parameters of the ICP-EKF localiser.

    Args:
        alpha1: Rotation noise from rotation of the prediction, rad^2 / rad^2 (MCL's).
        alpha2: Rotation noise from translation, rad^2 / m^2.
        alpha3: Translation noise from translation, m^2 / m^2.
        alpha4: Translation noise from rotation, m^2 / rad^2.
        update_min_d: Odometry travel before the filter updates (m), as MCL's.
        update_min_a: Odometry turn before the filter updates (rad).
        max_beams: Beams registered per scan, picked evenly (MCL's ``max_beams`` is 60).
        max_dist_m: End points farther than this from the nearest wall face are outliers (m).
        huber_m: Residuals beyond this are down-weighted (Huber) (m).
        iterations: Most Gauss-Newton iterations per scan.
        step_tolerance: Stop when a step moves less than this (m; heading in rad x 1 m).
        point_std_m: Noise of one end point's residual (m): range noise and map cells.
        cov_scale: The registration's covariance is multiplied by this: neighbouring beams
            see the same wall and are far from independent.
        min_std_m: Floor of the measurement's std in x and y (m).
        min_std_yaw_rad: Floor of the measurement's heading std (rad).
        min_inliers: Fewer inlying end points than this: no correction.
        gate_chi2: Innovations with a squared Mahalanobis distance above this are dropped
            (16.27: the chi-square 99.9 % quantile at 3 degrees of freedom).
    """

    alpha1: NonNegativeFloat = 0.2
    alpha2: NonNegativeFloat = 0.2
    alpha3: NonNegativeFloat = 0.2
    alpha4: NonNegativeFloat = 0.2
    update_min_d: NonNegativeFloat = 0.25
    update_min_a: NonNegativeFloat = 0.2
    max_beams: Count = 180
    max_dist_m: PositiveFloat = 0.5
    huber_m: PositiveFloat = 0.05
    iterations: Count = 15
    step_tolerance: PositiveFloat = 1e-4
    point_std_m: PositiveFloat = 0.05
    cov_scale: PositiveFloat = 10.0
    min_std_m: PositiveFloat = 0.01
    min_std_yaw_rad: PositiveFloat = 0.005
    min_inliers: Count = 10
    gate_chi2: PositiveFloat = 16.27

    @property
    def odometry_noise(self) -> OdometryNoise:
        """The prediction's noise, ``alpha1..alpha4``."""
        return OdometryNoise(self.alpha1, self.alpha2, self.alpha3, self.alpha4)


@dataclass(frozen=True, eq=False)
class DistanceMap:
    """The map's signed distance to the nearest wall face, for point-to-line registration.

    Args:
        fields: ``(H, W, 3)`` at the cell centres: the signed distance (m; positive in free
            and unknown space, negative inside occupied cells, zero on the faces between)
            and its x and y derivatives (grid frame).
        resolution_m: Cell side (m).
        origin: ``(3,)`` world pose of the grid frame.
    """

    fields: NDArray[np.float64]
    resolution_m: float
    origin: NDArray[np.float64]

    @classmethod
    def from_grid(cls, grid: OccupancyGrid, clip_m: float) -> DistanceMap:
        """The signed distance field of ``grid``'s occupied cells, clipped to ``+-clip_m``.

        Raises:
            InputError: The grid has no occupied cell (nothing to register to).
        """
        occ = grid.occupied
        if not occ.any():
            raise InputError(
                "the map has no occupied cells to register scans to",
                field="grid",
                hint="use a map with walls or obstacles",
            )
        res = grid.resolution_m
        sdf = (distance_transform_edt(~occ) - distance_transform_edt(occ)) * res
        sdf = np.clip(sdf, -clip_m, clip_m)
        grad_y, grad_x = np.gradient(sdf, res)
        return cls(np.stack([sdf, grad_x, grad_y], axis=-1), res, grid.origin.copy())

    def lookup(
        self, points_grid: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Bilinear ``(N, 3)`` (distance, d/dx, d/dy) and the inside-the-map mask ``(N,)``
        at grid-frame points."""
        h, w, _ = self.fields.shape
        u = points_grid[:, 0] / self.resolution_m - 0.5
        v = points_grid[:, 1] / self.resolution_m - 0.5
        inside = (u >= 0.0) & (u < w - 1) & (v >= 0.0) & (v < h - 1)
        u = np.clip(u, 0.0, w - 1.000001)
        v = np.clip(v, 0.0, h - 1.000001)
        i, j = v.astype(np.int64), u.astype(np.int64)
        fu, fv = (u - j)[:, None], (v - i)[:, None]
        f = self.fields
        top = f[i, j] * (1.0 - fu) + f[i, j + 1] * fu
        bottom = f[i + 1, j] * (1.0 - fu) + f[i + 1, j + 1] * fu
        return top * (1.0 - fv) + bottom * fv, inside


@dataclass(frozen=True)
class ScanMatch:
    """A scan registered to the map.

    Args:
        pose: ``(3,)`` registered world pose.
        cov: ``(3, 3)`` its covariance, ``point_std^2 H^-1`` (m^2, rad^2), world frame.
        inliers: End points used in the last iteration.
        iterations: Gauss-Newton iterations run.
    """

    pose: NDArray[np.float64]
    cov: NDArray[np.float64]
    inliers: int
    iterations: int


def register_scan(
    dmap: DistanceMap, points_sensor: ArrayLike, init_pose: ArrayLike, config: IcpEkfConfig
) -> ScanMatch:
    """Point-to-line ICP of sensor-frame end points against the map, from ``init_pose``.

    Minimises ``sum_i rho(d(R p_i + t))`` over the pose, with ``d`` the signed distance to
    the nearest wall face and ``rho`` Huber's loss, by Gauss-Newton (vectorised over the
    points).

    Args:
        dmap: The map's distance field.
        points_sensor: ``(B, 2)`` finite end points in the sensor frame (m).
        init_pose: ``(3,)`` initial world pose of the sensor.
        config: Outlier distance, Huber scale, iterations, noise.
    """
    p = np.asarray(points_sensor, dtype=float).reshape(-1, 2)
    x = compose(inverse(dmap.origin), as_poses(init_pose).reshape(3)).reshape(3)
    h = np.zeros((3, 3))
    inliers, it = 0, 0
    for it in range(1, config.iterations + 1):  # noqa: B007 (the count is returned)
        c, s = math.cos(x[2]), math.sin(x[2])
        rx = c * p[:, 0] - s * p[:, 1]
        ry = s * p[:, 0] + c * p[:, 1]
        world = np.column_stack([rx + x[0], ry + x[1]])
        values, inside = dmap.lookup(world)
        ok = inside & (np.abs(values[:, 0]) < config.max_dist_m)
        inliers = int(ok.sum())
        if inliers < config.min_inliers:
            break
        d, g = values[ok, 0], values[ok, 1:]
        # d/dtheta of R p is (-ry, rx).
        jac = np.column_stack([g[:, 0], g[:, 1], -g[:, 0] * ry[ok] + g[:, 1] * rx[ok]])
        w = np.minimum(1.0, config.huber_m / np.maximum(np.abs(d), 1e-12))
        h = (jac * w[:, None]).T @ jac
        b = (jac * w[:, None]).T @ d
        damped = h + HESSIAN_DAMPING * max(np.trace(h), 1.0) * np.eye(3)
        step = -np.linalg.solve(damped, b)
        x = x + step
        x[2] = wrap_scalar(float(x[2]))
        if math.hypot(step[0], step[1]) + abs(step[2]) < config.step_tolerance:
            break
    cov_frame = _covariance(h, config)
    rot = _rotation(dmap.origin[2])
    pose = compose(dmap.origin, x).reshape(3)
    return ScanMatch(pose, rot @ cov_frame @ rot.T, inliers, it)


def _covariance(h: NDArray[np.float64], config: IcpEkfConfig) -> NDArray[np.float64]:
    """``cov_scale * point_std^2 * H^-1``, each direction's variance capped."""
    vals, vecs = np.linalg.eigh(0.5 * (h + h.T))
    var = np.minimum(
        config.cov_scale * config.point_std_m**2 / np.maximum(vals, 1e-300), UNCONSTRAINED_VAR
    )
    return (vecs * var) @ vecs.T


def _rotation(yaw: float) -> NDArray[np.float64]:
    """The rotation of a covariance over ``(x, y, yaw)`` by a frame turned by ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _PoseEKF(ExtendedKalmanFilter):
    """filterpy's EKF with the SE(2) prediction ``x <- x (+) u`` for an odometry increment."""

    def predict_x(self, u: NDArray[np.float64] = 0) -> None:
        self.x = compose(self.x.reshape(3), u).reshape(3, 1)
        self.x[2, 0] = wrap_scalar(float(self.x[2, 0]))


def _residual(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a - b`` with the heading difference wrapped to (-pi, pi]; any shape of 3 values."""
    r = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    flat = r.reshape(-1)
    flat[2] = wrap_scalar(float(flat[2]))
    return r


class IcpEkfLocaliser:
    """EKF over ``(x, y, yaw)``: odometry predicts, point-to-line ICP to the map corrects.

    Implements :class:`~testbed.localisation.protocol.Localiser`.

    Args:
        grid: The map (its occupied cells are what scans are registered to).
        lidar: The lidar the scans come from (its beams are subsampled to ``max_beams``;
            its ``mount`` takes their end points to the base frame).
        config: Filter and registration parameters.
    """

    def __init__(
        self, grid: OccupancyGrid, lidar: LidarSpec, config: IcpEkfConfig | None = None
    ) -> None:
        self.config = IcpEkfConfig() if config is None else config
        self._lidar = lidar
        self._map = DistanceMap.from_grid(grid, 2.0 * self.config.max_dist_m)
        self._ekf = _PoseEKF(dim_x=3, dim_z=3)
        self._odom: NDArray[np.float64] | None = None  # the newest odometry pose
        self._odom_used: NDArray[np.float64] | None = None  # at the last filter update
        # Registrations since the reset: fused, and dropped by the gate.
        self.accepted = 0
        self.rejected = 0

    def reset(self, pose: ArrayLike, cov: ArrayLike) -> None:
        try:
            mean = as_poses(pose).reshape(3)
        except ValueError as exc:
            raise InputError(str(exc), field="pose") from None
        c = np.asarray(cov, dtype=float)
        if c.shape != (3, 3) or not np.all(np.isfinite(c)):
            raise InputError(f"must be a finite (3, 3) matrix, got {c.shape}", field="cov")
        self._ekf.x = mean.reshape(3, 1).copy()
        self._ekf.P = c.copy()
        self._odom = self._odom_used = None
        self.accepted = self.rejected = 0

    def update_odometry(self, odom_pose: ArrayLike) -> None:
        self._odom = as_poses(odom_pose).reshape(3).copy()
        if self._odom_used is None:
            self._odom_used = self._odom

    def update_scan(self, scan: Scan) -> bool:
        """Predict by the odometry since the last update and correct with this scan, once
        the odometry moved enough; returns whether the estimate changed."""
        if self._odom is None or self._odom_used is None:
            raise RuntimeError("update_odometry() must come before update_scan()")
        cfg = self.config
        moved = math.hypot(*(self._odom[:2] - self._odom_used[:2]))
        turned = abs(wrap_scalar(float(self._odom[2] - self._odom_used[2])))
        if moved < cfg.update_min_d and turned < cfg.update_min_a:
            return False
        self._predict(self._odom_used, self._odom)
        self._odom_used = self._odom
        self._correct(scan)
        return True

    def _predict(self, odom_from: NDArray[np.float64], odom_to: NDArray[np.float64]) -> None:
        """``x <- x (+) u``, ``P <- F P F^T + G M G^T`` with ``M`` the increment's noise."""
        u = relative(odom_from, odom_to).reshape(3)
        rot1, trans, rot2 = odometry_increment(odom_from, odom_to)
        var = np.square(self.config.odometry_noise.stds(rot1, trans, rot2))
        heading = float(self._ekf.x[2, 0]) + rot1
        c, s = math.cos(heading), math.sin(heading)
        # Jacobians of (x + trans cos(yaw + rot1), y + trans sin(...), yaw + rot1 + rot2) in
        # the state and in (rot1, trans, rot2).
        self._ekf.F = np.array([[1.0, 0.0, -trans * s], [0.0, 1.0, trans * c], [0.0, 0.0, 1.0]])
        g = np.array([[-trans * s, c, 0.0], [trans * c, s, 0.0], [1.0, 0.0, 1.0]])
        self._ekf.Q = g @ np.diag(var) @ g.T
        self._ekf.predict(u)

    def _correct(self, scan: Scan) -> None:
        """Register the scan from the prediction; fuse the pose if it passes the gate."""
        cfg = self.config
        points = self._lidar.to_base(_subsampled_points(scan, cfg.max_beams))
        prior = self._ekf.x.reshape(3).copy()
        match = register_scan(self._map, points, prior, cfg)
        if match.inliers < cfg.min_inliers:
            return
        floor = np.array([cfg.min_std_m, cfg.min_std_m, cfg.min_std_yaw_rad]) ** 2
        r = match.cov + np.diag(floor)
        innovation = _residual(match.pose, prior)
        if float(innovation @ np.linalg.solve(self._ekf.P + r, innovation)) > cfg.gate_chi2:
            self.rejected += 1
            return
        self.accepted += 1
        self._ekf.update(
            match.pose.reshape(3, 1), lambda _x: _H, lambda x: x, R=r, residual=_residual
        )
        self._ekf.x[2, 0] = wrap_scalar(float(self._ekf.x[2, 0]))
        self._ekf.P = 0.5 * (self._ekf.P + self._ekf.P.T)

    def estimate(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self._ekf.x.reshape(3).copy(), np.array(self._ekf.P, dtype=float)


def _subsampled_points(scan: Scan, max_beams: int) -> NDArray[np.float64]:
    """``(M, 2)`` sensor-frame end points of ``max_beams`` evenly picked beams, valid ones."""
    n = len(scan.ranges_m)
    idx = np.unique(np.round(np.linspace(0, n - 1, min(n, max_beams))).astype(np.int64))
    r, a = scan.ranges_m[idx], scan.angles_rad[idx]
    ok = np.isfinite(r)
    return np.column_stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])])
