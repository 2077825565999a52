"""The localiser protocol: what the closed loop, replay and regression need of a localiser.

A localiser is any object with four methods (a structural :class:`typing.Protocol`; no base
class to inherit):

- ``reset(pose, cov)``: start over from a ``(3,)`` pose ``(x, y, yaw)`` (map frame, m and
  rad) with a ``(3, 3)`` covariance (m^2, rad^2).
- ``update_odometry(odom_pose)``: the newest ``(3,)`` odometry pose (odometry frame; only
  differences between calls mean anything). The loop calls it before every scan, a replayed
  bag with every odometry message.
- ``update_scan(scan)``: a :class:`~worlds.lidar.Scan` taken at the newest odometry pose;
  returns whether the estimate changed (a filter may skip scans, as nav2 AMCL's
  ``update_min_d`` gating does). The first scan after a reset is always followed by an
  :meth:`Localiser.estimate` call. ``scan.pose_world`` is the simulator's ground truth:
  a localiser must not read it.
- ``estimate()``: ``(3,)`` mean and ``(3, 3)`` covariance, map frame.

Optionally ``particles``: an ``(N, 3)`` array of map-frame poses (a property or attribute),
drawn in figures and counted in ``steps.csv`` (:func:`particle_count`); localisers without
one report no particles. Optionally ``log_likelihoods(poses, scan)``: the localiser's sensor
model, ``(N,)`` ``log p(scan | pose)``, which the introspection monitor then uses (without
one it uses MCL's likelihood field on the map).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.lidar import Scan
from worlds.se2 import compose, relative

# The methods a class must have to be a localiser (``particles`` is optional).
PROTOCOL_METHODS = ("reset", "update_odometry", "update_scan", "estimate")


@runtime_checkable
class Localiser(Protocol):
    """A pose estimator fed with odometry and scans (see the module docstring)."""

    def reset(self, pose: ArrayLike, cov: ArrayLike) -> None:
        """Start from a ``(3,)`` pose with a ``(3, 3)`` covariance, map frame."""

    def update_odometry(self, odom_pose: ArrayLike) -> None:
        """Take the newest ``(3,)`` odometry pose, odometry frame."""

    def update_scan(self, scan: Scan) -> bool:
        """Take a scan at the newest odometry pose; return whether the estimate changed."""

    def estimate(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(3,)`` mean and ``(3, 3)`` covariance, map frame."""


def missing_methods(cls: type) -> list[str]:
    """The protocol methods a class lacks (or has as non-callables); empty for a localiser."""
    return [name for name in PROTOCOL_METHODS if not callable(getattr(cls, name, None))]


def particles_of(localiser: object) -> NDArray[np.float64] | None:
    """A localiser's ``(N, 3)`` particles, or ``None`` when it has none."""
    particles = getattr(localiser, "particles", None)
    return None if particles is None else np.asarray(particles).reshape(-1, 3)


def particle_count(localiser: object) -> int:
    """How many particles a localiser holds (0 for one without particles)."""
    particles = particles_of(localiser)
    return 0 if particles is None else len(particles)


class CarriedEstimate:
    """A localiser fed odometry and scans, and its estimate carried forward by odometry.

    Between the localiser's updates the estimate is its last mean composed with the
    odometry since then, as nav2 publishes it through the map -> odom transform; the
    covariance is the last one, not propagated. The closed loop and a replayed bag both
    step a localiser through this.

    Args:
        localiser: The localiser (already reset).
    """

    def __init__(self, localiser: Localiser) -> None:
        self.localiser = localiser
        self._anchor_mean = np.zeros(3)
        self._anchor_odom = np.zeros(3)
        self._cov = np.zeros((3, 3))

    def anchor(self, pose: ArrayLike, cov: ArrayLike, odom_pose: ArrayLike) -> None:
        """Carry ``pose`` with ``cov`` from ``odom_pose`` on (after a mid-run reset)."""
        self._anchor_mean = np.array(pose, dtype=float).reshape(3)
        self._anchor_odom = np.array(odom_pose, dtype=float).reshape(3)
        self._cov = np.array(cov, dtype=float).reshape(3, 3)

    def step(
        self, odom_pose: NDArray[np.float64], scan: Scan, first: bool
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Feed one odometry pose and its scan; ``(3,)`` estimate and ``(3, 3)`` covariance.

        Args:
            odom_pose: ``(3,)`` odometry pose, odometry frame.
            scan: The scan taken there.
            first: The first step after a reset: the estimate is read whatever the
                update returns.
        """
        self.localiser.update_odometry(odom_pose)
        if self.localiser.update_scan(scan) or first:
            self._anchor_mean, self._cov = self.localiser.estimate()
            self._anchor_odom = odom_pose
        estimate = compose(self._anchor_mean, relative(self._anchor_odom, odom_pose)).reshape(3)
        return estimate, self._cov
