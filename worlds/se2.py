"""SE(2) helpers over pose arrays.

A pose is ``(x, y, yaw)`` in metres and radians; functions take ``(3,)`` or ``(N, 3)``
arrays (any leading shape broadcasts) and return new arrays, never editing their inputs.
``compose(a, b)`` is the pose of frame ``b`` (expressed in ``a``) seen from the frame
``a`` is expressed in: ``T_wa * T_ab = T_wb``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

TWO_PI = 2.0 * np.pi


def wrap_angle(angle_rad: ArrayLike) -> NDArray[np.float64]:
    """Wrap angles to the half-open interval (-pi, pi]."""
    a = np.asarray(angle_rad, dtype=float)
    # Angles already in range are returned exactly, so wrapping is idempotent bit for bit;
    # only the others are wrapped (element by element, so the same values as wrapping all).
    outside = ~((a > -np.pi) & (a <= np.pi))
    if not outside.any():
        return a.copy()
    wrapped = np.pi - np.mod(np.pi - a, TWO_PI)
    # np.mod can round up to exactly 2*pi for tiny negative arguments.
    wrapped = np.where(wrapped <= -np.pi, wrapped + TWO_PI, wrapped)
    return np.where(outside, wrapped, a)


def wrap_scalar(angle_rad: float) -> float:
    """:func:`wrap_angle` for one Python float, without numpy's per-call overhead."""
    wrapped = angle_rad - TWO_PI * math.ceil((angle_rad - math.pi) / TWO_PI)
    return wrapped + TWO_PI if wrapped <= -math.pi else wrapped


def as_poses(poses: ArrayLike) -> NDArray[np.float64]:
    """Validate a pose array: float, last axis of size 3, every value finite."""
    p = np.asarray(poses, dtype=float)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ValueError(f"poses must have a last axis of size 3 (x, y, yaw), got shape {p.shape}")
    if not np.isfinite(p).all():  # the method: numpy's np.all wrapper costs more than the test
        raise ValueError("poses contain NaN or infinite values")
    return p


def wrap_float(angle_rad: float) -> float:
    """:func:`wrap_angle` of one float bit for bit: the same operations in Python (``%`` is
    ``np.mod``). :func:`wrap_scalar` is quicker and may differ in the last bit outside
    (-pi, pi]."""
    if -math.pi < angle_rad <= math.pi:
        return angle_rad
    wrapped = math.pi - (math.pi - angle_rad) % TWO_PI
    return wrapped + TWO_PI if wrapped <= -math.pi else wrapped


def compose(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Compose poses: ``T_a * T_b`` (``b`` is expressed in the frame of ``a``)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape == b.shape == (3,):
        # One pose each (the loop's every step): the same arithmetic on Python floats,
        # in the same order, without numpy's per-call overhead; math's cos and sin are
        # libm's, numpy's may differ in the last bit (``tests/worlds/test_se2.py`` bounds it).
        (xa, ya, ta), (xb, yb, tb) = a.tolist(), b.tolist()
        c, s = math.cos(ta), math.sin(ta)
        return np.array([xa + c * xb - s * yb, ya + s * xb + c * yb, wrap_float(ta + tb)])
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(p: ArrayLike) -> NDArray[np.float64]:
    """Inverse pose: ``T_p^-1``, so that ``compose(p, inverse(p))`` is the identity."""
    p = np.asarray(p, dtype=float)
    if p.shape == (3,):  # one pose: as in compose
        x, y, t = p.tolist()
        c, s = math.cos(t), math.sin(t)
        return np.array([-c * x - s * y, s * x - c * y, wrap_float(-t)])
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    x = -c * p[..., 0] - s * p[..., 1]
    y = s * p[..., 0] - c * p[..., 1]
    return np.stack([x, y, wrap_angle(-p[..., 2])], axis=-1)


def relative(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Pose of ``b`` seen from ``a``: ``T_a^-1 * T_b``, so ``compose(a, relative(a, b)) == b``."""
    return compose(inverse(a), b)


def segment_lengths(points: ArrayLike) -> NDArray[np.float64]:
    """``(K - 1,)`` lengths of the segments of a polyline of ``(K, 2)`` points (or of the
    ``x, y`` of ``(K, 3)`` poses); empty for fewer than two points."""
    p = np.asarray(points, dtype=float)
    if len(p) < 2:
        return np.zeros(0)
    return np.hypot(*np.diff(p[:, :2], axis=0).T)


def transform_points(pose: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Map points from a pose's local frame to the frame the pose is expressed in.

    Args:
        pose: ``(3,)`` or ``(..., 3)`` pose(s).
        points: ``(M, 2)`` points in the local frame, or ``(..., M, 2)`` broadcasting with
            ``pose``'s leading shape, or one ``(2,)`` point.

    Returns:
        Points of shape ``(..., M, 2)`` (``(2,)`` for one point and one pose).
    """
    pose = np.asarray(pose, dtype=float)
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 1 and pose.ndim == 1:
        return transform_points(pose, pts[None, :])[0]
    c = np.cos(pose[..., 2])[..., None]
    s = np.sin(pose[..., 2])[..., None]
    x = pose[..., 0, None] + c * pts[..., 0] - s * pts[..., 1]
    y = pose[..., 1, None] + s * pts[..., 0] + c * pts[..., 1]
    return np.stack([x, y], axis=-1)


@dataclass(frozen=True)
class Pose2:
    """One SE(2) pose: x, y in metres, yaw in radians."""

    x: float
    y: float
    yaw: float

    @classmethod
    def from_array(cls, p: ArrayLike) -> Pose2:
        x, y, yaw = as_poses(p).reshape(3)
        return cls(float(x), float(y), float(wrap_angle(yaw)))

    def as_array(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, self.yaw])

    def __matmul__(self, other: Pose2) -> Pose2:
        return Pose2.from_array(compose(self.as_array(), other.as_array()))

    def inverse(self) -> Pose2:
        return Pose2.from_array(inverse(self.as_array()))
