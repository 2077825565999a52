"""The odometry motion model of Thrun, Burgard and Fox, *Probabilistic Robotics*, 5.4.

One model, two users: the simulator corrupts its true increments with it
(:mod:`testbed.sim.simulator`) and the localiser samples particle motion from it
(:mod:`testbed.localisation.mcl`). This module has no PyBullet dependency.

An increment is ``(rot1, trans, rot2)``: turn ``rot1`` towards the chord of the motion,
drive ``trans`` metres along it (``trans >= 0``), turn ``rot2`` to the final heading. A
reversing robot has ``rot1`` near pi: its chord points behind it.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.config import NonNegativeFloat, stage
from worlds.se2 import wrap_float, wrap_scalar

# Below this half turn |w dt / 2| the chord factor sin(x)/x uses its Taylor series (no 0/0).
_SMALL_ANGLE_RAD = 1e-8

# Below this chord length (m) the chord's direction is rounding noise, so
# :func:`odometry_increment` sets ``rot1 = 0`` and puts the whole turn in ``rot2``, as
# nav2_amcl's differential motion model does (its threshold is 0.01 m). Otherwise a pure
# rotation with a millimetre of jitter would get a random ``rot1`` of up to pi and, through
# ``alpha1``, a rotation noise of up to ``sqrt(alpha1) * pi / 2``.
MIN_CHORD_FOR_HEADING_M = 0.01


@stage("odometry")
class OdometryNoise:
    """Noise of the odometry motion model (Probabilistic Robotics, table 5.6).

    The true increment of a step, ``rot1`` (turn towards the chord), ``trans`` (chord
    length) and ``rot2`` (final turn), is corrupted by zero-mean Gaussian noise with
    variances::

        var(rot1)  = alpha1 * rot1**2 + alpha2 * trans**2
        var(trans) = alpha3 * trans**2 + alpha4 * (rot1**2 + rot2**2)
        var(rot2)  = alpha1 * rot2**2 + alpha2 * trans**2

    (the convention of ROS ``amcl``'s ``odom_alpha1..4``). Noise is drawn per step, so
    drift depends on the step length ``d`` as well as the distance ``D``: driving straight,
    the along-track std after ``D`` metres is ``sqrt(alpha3 * D * d)`` and the heading
    std ``sqrt(2 * alpha2 * D * d)``. The defaults give 22 % of a step's translation and
    rotation as std (``sqrt(0.05)``) and 0.1 rad of rotation std per metre of a step
    (``sqrt(0.01)``): after 10 m in 5 cm steps, about 0.16 m along track and 0.1 rad of
    heading, a modest differential-drive base. :meth:`zero` gives perfect odometry.

    Args:
        alpha1: Rotation noise from rotation (rad^2 / rad^2).
        alpha2: Rotation noise from translation (rad^2 / m^2).
        alpha3: Translation noise from translation (m^2 / m^2).
        alpha4: Translation noise from rotation (m^2 / rad^2).
    """

    alpha1: NonNegativeFloat = 0.05
    alpha2: NonNegativeFloat = 0.01
    alpha3: NonNegativeFloat = 0.05
    alpha4: NonNegativeFloat = 0.01

    @classmethod
    def zero(cls) -> OdometryNoise:
        """Perfect odometry: the odometry pose equals the true pose."""
        return cls(0.0, 0.0, 0.0, 0.0)

    def stds(self, rot1: float, trans: float, rot2: float) -> tuple[float, float, float]:
        """Standard deviations of the noise on ``(rot1, trans, rot2)`` (rad, m, rad).

        A reversing robot turns by about pi towards its chord; the rotation that drives
        the noise is then the smaller turn to the chord's reverse, as in ROS ``amcl``.
        """
        r1 = min(abs(rot1), abs(wrap_scalar(rot1 - math.pi)))
        r2 = min(abs(rot2), abs(wrap_scalar(rot2 - math.pi)))
        t2 = trans * trans
        return (
            math.sqrt(self.alpha1 * r1 * r1 + self.alpha2 * t2),
            math.sqrt(self.alpha3 * t2 + self.alpha4 * (r1 * r1 + r2 * r2)),
            math.sqrt(self.alpha1 * r2 * r2 + self.alpha2 * t2),
        )


def arc_increment(v_mps: float, w_radps: float, dt_s: float) -> tuple[float, float, float]:
    """The exact unicycle motion over ``dt_s`` as an odometry increment.

    Constant ``v`` and ``w`` drive an arc whose chord has length
    ``|2 v / w * sin(w dt / 2)|`` and points half-way through the turn.

    Args:
        v_mps: Forward speed (m/s); negative reverses.
        w_radps: Turn rate (rad/s), counter-clockwise positive.
        dt_s: Duration (s).

    Returns:
        ``(rot1, trans, rot2)``: turn to the chord (rad), chord length (m, >= 0), turn
        from the chord to the final heading (rad); ``rot1 + rot2 = w dt`` modulo 2 pi.
    """
    half_turn = 0.5 * w_radps * dt_s
    if abs(half_turn) < _SMALL_ANGLE_RAD:
        sinc = 1.0 - half_turn * half_turn / 6.0
    else:
        sinc = math.sin(half_turn) / half_turn
    chord = v_mps * dt_s * sinc
    rot1 = half_turn if chord >= 0.0 else wrap_scalar(half_turn + math.pi)
    return rot1, abs(chord), wrap_scalar(2.0 * half_turn - rot1)


def apply_increment(
    pose: tuple[float, float, float], rot1: float, trans: float, rot2: float
) -> tuple[float, float, float]:
    """Move a pose by an odometry increment: turn ``rot1``, go ``trans``, turn ``rot2``."""
    x, y, yaw = pose
    heading = yaw + rot1
    return x + trans * math.cos(heading), y + trans * math.sin(heading), wrap_scalar(heading + rot2)


def arc_points(
    pose: tuple[float, float, float], v_mps: float, w_radps: float, dt_s: float, n: int
) -> NDArray[np.float64]:
    """``(n, 2)`` positions on the exact arc at ``dt_s * (i + 1) / n``, ``i < n`` (the end
    point last)."""
    xy = np.empty((n, 2))
    for i in range(n):
        rot1, trans, rot2 = arc_increment(v_mps, w_radps, dt_s * (i + 1) / n)
        xy[i] = apply_increment(pose, rot1, trans, rot2)[:2]
    return xy


def odometry_increment(pose_a: ArrayLike, pose_b: ArrayLike) -> tuple[float, float, float]:
    """Thrun's decomposition of the motion between two odometry poses (table 5.6, lines 2-4).

    Args:
        pose_a: ``(3,)`` earlier odometry pose ``(x, y, yaw)``, odometry frame (m, m, rad).
        pose_b: ``(3,)`` later odometry pose, same frame.

    Returns:
        ``(rot1, trans, rot2)`` (rad, m, rad) with ``apply_increment(pose_a, ...) == pose_b``
        up to rounding. For a chord shorter than :data:`MIN_CHORD_FOR_HEADING_M`,
        ``rot1 = 0`` and the (sub-centimetre) translation is taken along the heading.
    """
    a = np.asarray(pose_a, dtype=float).reshape(3).tolist()
    b = np.asarray(pose_b, dtype=float).reshape(3).tolist()
    return increment_between(*a, *b)


def increment_between(
    xa: float, ya: float, yawa: float, xb: float, yb: float, yawb: float
) -> tuple[float, float, float]:
    """:func:`odometry_increment` of two poses given as Python floats (m, m, rad)."""
    dx, dy = xb - xa, yb - ya
    trans = math.hypot(dx, dy)
    rot1 = wrap_scalar(math.atan2(dy, dx) - yawa) if trans >= MIN_CHORD_FOR_HEADING_M else 0.0
    rot2 = wrap_scalar(yawb - yawa - rot1)
    return rot1, trans, rot2


def sample_odometry_motion(
    particles: ArrayLike,
    increment: tuple[float, float, float],
    noise: OdometryNoise,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """``sample_motion_model_odometry`` (table 5.6) for every particle at once.

    Each particle gets its own noisy increment: ``rot1 - s1 e1``, ``trans - st et``,
    ``rot2 - s2 e2`` with ``e ~ N(0, 1)`` and the standard deviations of
    :meth:`OdometryNoise.stds` (the ROS ``amcl`` variance convention, with the smaller
    turn to the chord or its reverse driving the noise of a reversing robot). The sign
    convention is the simulator's, so ``noise`` equal to the simulator's makes the
    particles spread exactly as its odometry drifts.

    Args:
        particles: ``(N, 3)`` poses ``(x, y, yaw)``, world frame (m, m, rad). Not modified.
        increment: ``(rot1, trans, rot2)`` from :func:`odometry_increment` (rad, m, rad).
        noise: The model's ``alpha1..alpha4``.
        rng: The only source of randomness; draws ``(N, 3)`` standard normals.

    Returns:
        ``(N, 3)`` moved particles, yaw wrapped to (-pi, pi].
    """
    q = np.ascontiguousarray(particles, dtype=float).reshape(-1, 3)
    return move_particles(q, *motion_draws(len(q), increment, noise, rng))


def motion_draws(
    n: int, increment: tuple[float, float, float], noise: OdometryNoise, rng: np.random.Generator
) -> tuple[NDArray[np.float64], float, float, float, float, float, float]:
    """What :func:`sample_odometry_motion` draws for ``n`` particles and passes on to
    :func:`move_particles`: the ``(n, 3)`` standard normals, the increment and its noise's
    standard deviations ``s1, st, s2``."""
    rot1, trans, rot2 = (float(v) for v in increment)
    s1, st, s2 = noise.stds(rot1, trans, rot2)
    return rng.standard_normal((n, 3)), rot1, trans, rot2, s1, st, s2


@numba.njit(cache=True)
def move_particles(q, e, rot1, trans, rot2, s1, st, s2):
    """Every particle of ``q`` moved by its noisy increment (``e``: its standard normals), in
    one compiled pass: the values of the plain numpy expressions to rounding (``math.cos``
    and ``math.sin`` are the C library's, numpy's may be its own SIMD kernels: a last-bit
    difference, which ``tests/sim/test_motion.py`` bounds; yaw wrapped as
    :func:`~worlds.se2.wrap_angle` does)."""
    n = q.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        heading = q[i, 2] + (rot1 - s1 * e[i, 0])
        t = trans - st * e[i, 1]
        out[i, 0] = q[i, 0] + t * math.cos(heading)
        out[i, 1] = q[i, 1] + t * math.sin(heading)
        out[i, 2] = wrap_compiled(heading + (rot2 - s2 * e[i, 2]))
    return out


# :func:`~worlds.se2.wrap_float` compiled, for the passes above: the same operations
# (``%`` is numpy's ``mod``: C's ``fmod`` moved to the divisor's sign).
wrap_compiled = numba.njit(cache=True)(wrap_float)
