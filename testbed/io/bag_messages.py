"""The messages of :mod:`testbed.io.bags`: our records as ROS 2 messages and back.

Poses ``(x, y, yaw)`` become ``geometry_msgs/Pose`` with the heading as a quaternion about
z; covariances over ``(x, y, yaw)`` the 6 x 6 ROS pose covariance (rows x, y, rot z);
scans ``sensor_msgs/LaserScan`` with float32 ranges and float32 ``angle_min`` /
``angle_increment``. :class:`AsStored` hands a localiser its inputs after that round trip,
so a live run sees what a replay of its bag will read. Message definitions: ROS 2 Humble's,
from the pure-Python ``rosbags`` library.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from testbed.localisation.protocol import Localiser, particles_of
from worlds.lidar import Scan

# ROS frame ids.
MAP_FRAME = "map"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
# The scan's frame when the lidar is mounted off the base (its pose on /tf_static).
LASER_FRAME = "laser"
# The ROS distribution whose message definitions are written.
TYPESTORE = "ROS2_HUMBLE"

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOM_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
POSE_COV_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"


def typestore() -> Any:
    """The message definitions of :data:`TYPESTORE`."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(getattr(Stores, TYPESTORE))


def stamp_ns(t_s: float) -> int:
    """Seconds as integer nanoseconds (a bag's time stamps)."""
    return round(t_s * 1e9)


def _yaw_to_quaternion(yaw: float) -> tuple[float, float]:
    """``(z, w)`` of the rotation about z by ``yaw``."""
    return math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def _quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Heading of a quaternion (its rotation about z; ROS's tf2 getYaw)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Messages:
    """Builds and reads the bag's messages with one typestore."""

    def __init__(self) -> None:
        self.ts = typestore()
        self.T = self.ts.types

    def header(self, stamp_ns: int, frame: str) -> Any:
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        return self.T["std_msgs/msg/Header"](
            stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame
        )

    def pose(self, pose: ArrayLike) -> Any:
        x, y, yaw = (float(v) for v in np.asarray(pose, dtype=float).reshape(3))
        qz, qw = _yaw_to_quaternion(yaw)
        return self.T["geometry_msgs/msg/Pose"](
            position=self.T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=self.T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=qz, w=qw),
        )

    def pose_with_cov(self, pose: ArrayLike, cov: ArrayLike) -> Any:
        c = np.asarray(cov, dtype=float).reshape(3, 3)
        full = np.zeros((6, 6))
        idx = [0, 1, 5]  # x, y, rotation about z
        full[np.ix_(idx, idx)] = c
        return self.T["geometry_msgs/msg/PoseWithCovariance"](
            pose=self.pose(pose), covariance=full.reshape(36)
        )

    def scan(
        self,
        scan: Scan,
        stamp_ns: int,
        max_range_m: float,
        scan_time_s: float,
        frame: str = BASE_FRAME,
    ) -> Any:
        angles = scan.angles_rad
        increment = float(angles[1] - angles[0]) if len(angles) > 1 else 0.0
        return self.T[SCAN_TYPE](
            header=self.header(stamp_ns, frame),
            angle_min=float(angles[0]),
            angle_max=float(angles[-1]),
            angle_increment=increment,
            time_increment=0.0,
            scan_time=scan_time_s,
            range_min=0.0,
            range_max=float(max_range_m),
            ranges=np.asarray(scan.ranges_m, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )

    def odometry(self, odom_pose: ArrayLike, stamp_ns: int) -> Any:
        zero = self.T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        return self.T[ODOM_TYPE](
            header=self.header(stamp_ns, ODOM_FRAME),
            child_frame_id=BASE_FRAME,
            pose=self.pose_with_cov(odom_pose, np.zeros((3, 3))),
            twist=self.T["geometry_msgs/msg/TwistWithCovariance"](
                twist=self.T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                covariance=np.zeros(36),
            ),
        )

    def tf(self, odom_pose: ArrayLike, stamp_ns: int) -> Any:
        """``odom -> base_link`` at the odometry pose."""
        return self.T[TF_TYPE](
            transforms=[self.transform(odom_pose, stamp_ns, ODOM_FRAME, BASE_FRAME)]
        )

    def tf_static(self, mount: ArrayLike, base: str = BASE_FRAME) -> Any:
        """``base -> laser`` at the lidar's mount (once, stamp 0)."""
        return self.T[TF_TYPE](transforms=[self.transform(mount, 0, base, LASER_FRAME)])

    def transform(self, pose: ArrayLike, stamp_ns: int, parent: str, child: str) -> Any:
        """``geometry_msgs/TransformStamped`` from ``parent`` to ``child`` at ``pose``."""
        p = self.pose(pose)
        transform = self.T["geometry_msgs/msg/Transform"](
            translation=self.T["geometry_msgs/msg/Vector3"](x=p.position.x, y=p.position.y, z=0.0),
            rotation=p.orientation,
        )
        return self.T["geometry_msgs/msg/TransformStamped"](
            header=self.header(stamp_ns, parent), child_frame_id=child, transform=transform
        )

    def pose_stamped(self, pose: ArrayLike, stamp_ns: int) -> Any:
        return self.T[POSE_TYPE](header=self.header(stamp_ns, MAP_FRAME), pose=self.pose(pose))

    def pose_cov_stamped(self, pose: ArrayLike, cov: ArrayLike, stamp_ns: int) -> Any:
        return self.T[POSE_COV_TYPE](
            header=self.header(stamp_ns, MAP_FRAME), pose=self.pose_with_cov(pose, cov)
        )


def stamp_s(msg: Any) -> float:
    """A message's header stamp in seconds."""
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def pose_from_msg(pose: Any) -> NDArray[np.float64]:
    """``(3,)`` ``(x, y, yaw)`` of a ``geometry_msgs/Pose``."""
    q = pose.orientation
    return np.array([pose.position.x, pose.position.y, _quaternion_to_yaw(q.x, q.y, q.z, q.w)])


def cov_from_msg(covariance: ArrayLike) -> NDArray[np.float64]:
    """``(3, 3)`` covariance over ``(x, y, yaw)`` of a 6 x 6 ROS pose covariance."""
    full = np.asarray(covariance, dtype=float).reshape(6, 6)
    idx = [0, 1, 5]
    return full[np.ix_(idx, idx)].copy()


def transform_from_msg(transform: Any) -> NDArray[np.float64]:
    """``(3,)`` ``(x, y, yaw)`` of a ``geometry_msgs/Transform`` (its planar part)."""
    q = transform.rotation
    t = transform.translation
    return np.array([t.x, t.y, _quaternion_to_yaw(q.x, q.y, q.z, q.w)])


def stored_pose(pose: ArrayLike) -> NDArray[np.float64]:
    """``(3,)`` a pose as a bag gives it back (yaw through a quaternion)."""
    return pose_from_msg(Messages().pose(pose))


def scan_from_msg(msg: Any) -> Scan:
    """A :class:`~worlds.lidar.Scan` of a ``sensor_msgs/LaserScan``, read as REP 117 and nav2
    AMCL read it: NaN stays a dropped beam (``nan``); readings at or below ``range_min``
    (``0``, ``-inf``: too close, or a driver's no-return), at or beyond ``range_max``, and
    ``+inf`` are no-returns (``inf``), which the likelihood field skips as nav2 skips
    max-range readings. Any ``angle_min`` and ``angle_increment``; beam ``i`` is at
    ``angle_min + i * angle_increment``."""
    r = np.asarray(msg.ranges, dtype=np.float32).astype(float)
    angles = float(np.float32(msg.angle_min)) + np.arange(len(r)) * float(
        np.float32(msg.angle_increment)
    )
    with np.errstate(invalid="ignore"):
        outside = (r <= msg.range_min) | (r >= msg.range_max)
    r[outside] = np.inf
    return Scan(r, angles, stamp_s=stamp_s(msg))


class AsStored:
    """A localiser that sees its inputs as a bag stores them (see the module docstring).

    Args:
        inner: The localiser.
        max_range_m: The lidar's range (the scans' ``range_max``).
    """

    def __init__(self, inner: Localiser, max_range_m: float) -> None:
        self.inner = inner
        self.max_range_m = max_range_m
        self._msgs = Messages()
        # The last reset's pose and covariance, as given (the bag's initial pose).
        self.reset_to: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None

    def reset(self, pose: ArrayLike, cov: ArrayLike) -> None:
        self.reset_to = (np.asarray(pose, dtype=float), np.asarray(cov, dtype=float))
        msg = self._msgs.pose_with_cov(pose, cov)
        self.inner.reset(pose_from_msg(msg.pose), cov_from_msg(msg.covariance))

    def update_odometry(self, odom_pose: ArrayLike) -> None:
        self.inner.update_odometry(pose_from_msg(self._msgs.pose(odom_pose)))

    def update_scan(self, scan: Scan) -> bool:
        msg = self._msgs.scan(scan, stamp_ns(scan.stamp_s), self.max_range_m, 0.0)
        return self.inner.update_scan(scan_from_msg(msg))

    def estimate(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.inner.estimate()

    @property
    def particles(self) -> NDArray[np.float64] | None:
        return particles_of(self.inner)
