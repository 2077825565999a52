"""2D lidar description and scans.

A :class:`Scan` stores one range per beam. Invalid beams are kept in place so beam ``i``
always has angle ``angles_rad[i]``: ``inf`` means no return within the maximum range,
``nan`` a dropped beam. :meth:`Scan.points` drops them.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, ValidationInfo, field_validator

from worlds.config import Count, NonNegativeFloat, PositiveFloat, Probability, Real, stage
from worlds.errors import InputError
from worlds.se2 import as_poses, transform_points

FULL_CIRCLE_RAD = 2.0 * np.pi

# Fields that say how a simulator produces the ranges, not what the sensor measures: the
# alignability maps (computed on the grid whatever the simulator does) do not depend on them.
SIMULATION_FIELDS = ("backend", "grid_resolution_m", "table_angle_bins")


@stage("lidar")
class LidarSpec:
    """A planar lidar on the robot: by default at its centre, facing its heading.

    The defaults describe a 30 m-class scanner (Hokuyo UTM-30LX, SICK LMS1xx: 30 m range,
    1-3 cm range noise), the sensor nav2 warehouse robots carry. The source study of the
    alignability maps cropped its lidar to 6 m to provoke localisation errors; do that with
    ``max_range_m=6``.

    Args:
        beams: Number of beams.
        fov_rad: Field of view, centred on the heading. A full circle does not repeat
            the first beam at the end.
        max_range_m: Ranges beyond this are no-returns (``inf``); may be infinite.
        min_range_m: Ranges below this are no-returns too (hits on the robot itself).
        range_noise_std_m: Standard deviation of additive Gaussian range noise.
        dropout_prob: Probability that a beam returns nothing (``nan``).
        backend: How the simulator casts the beams: ``pybullet`` (ray tests against the
            physical boxes: exact faces and corners), ``grid`` (:func:`worlds.raycast.raycast`
            on the world rasterised at ``grid_resolution_m``: exact for that grid, about
            10x faster per scan) or ``table`` (a range per cell and angle bin precomputed
            on that grid, :mod:`worlds.raycast_table`: one load per beam, directions
            quantised to ``table_angle_bins``; for RL and screening, where exactness at a
            degree does not matter). The same noise model and :class:`Scan` contract
            apply to all three.
        grid_resolution_m: Cell size of the rasterised world the ``grid`` and ``table``
            backends cast on (m).
        table_angle_bins: Angle bins over the full circle of the ``table`` backend.
        mount: The lidar's pose in the robot's base frame, ``(x_m, y_m, yaw_rad)`` (ROS's
            base_link -> laser transform): scans are in the lidar's frame, and the
            simulator casts from, and the localisers read end points through, this pose.
    """

    beams: Count = 360
    fov_rad: PositiveFloat = FULL_CIRCLE_RAD
    max_range_m: Annotated[PositiveFloat, Field(allow_inf_nan=True)] = 30.0
    min_range_m: NonNegativeFloat = 0.05
    range_noise_std_m: NonNegativeFloat = 0.02
    dropout_prob: Probability = 0.0
    backend: Literal["pybullet", "grid", "table"] = "pybullet"
    grid_resolution_m: PositiveFloat = 0.05
    table_angle_bins: Count = 360
    mount: tuple[Real, Real, Real] = (0.0, 0.0, 0.0)

    @field_validator("fov_rad")
    @classmethod
    def _fov_at_most_a_circle(cls, value: float) -> float:
        if not value <= FULL_CIRCLE_RAD + 1e-9:
            raise ValueError("must be at most 2 pi")
        return value

    @field_validator("min_range_m")
    @classmethod
    def _min_below_max(cls, value: float, info: ValidationInfo) -> float:
        if "max_range_m" in info.data and not value < info.data["max_range_m"]:
            raise ValueError("must be below max_range_m")
        return value

    @property
    def mounted(self) -> bool:
        """Whether the lidar sits off the robot's centre or turned from its heading."""
        return any(v != 0.0 for v in self.mount)

    def to_base(self, points_sensor: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(M, 2)`` sensor-frame points in the robot's base frame (the same array when
        the lidar is not :attr:`mounted`)."""
        if not self.mounted:
            return points_sensor
        return transform_points(np.asarray(self.mount, dtype=float), points_sensor)

    @property
    def full_circle(self) -> bool:
        return self.fov_rad >= FULL_CIRCLE_RAD - 1e-9

    def angles(self) -> NDArray[np.float64]:
        """Beam angles in the sensor frame, ``(beams,)`` radians, right to left."""
        if self.full_circle:
            return -np.pi + FULL_CIRCLE_RAD * np.arange(self.beams) / self.beams
        if self.beams == 1:
            return np.zeros(1)
        return np.linspace(-self.fov_rad / 2.0, self.fov_rad / 2.0, self.beams)

    def corrupt(self, true_ranges_m: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
        """Apply the sensor's noise to exact ranges.

        Args:
            true_ranges_m: ``(..., beams)`` exact ranges; ``inf`` for no hit.
            rng: The only source of randomness.

        Returns:
            Noisy ranges of the same shape: Gaussian noise on hits, ``inf`` outside
            ``[min_range_m, max_range_m]``, ``nan`` for dropped beams.
        """
        r = np.asarray(true_ranges_m, dtype=float)
        # Every beam's noise, then every beam's dropout draw, whatever the probability.
        noisy = rng.normal(0.0, self.range_noise_std_m, size=r.shape)
        dropout_draws = rng.random(r.shape)
        flat = r.ndim == 1 and r.flags.c_contiguous  # a scan: no reshaping
        _corrupt_kernel()(
            r if flat else np.ascontiguousarray(r).reshape(-1),
            noisy if flat else noisy.reshape(-1),
            dropout_draws if flat else dropout_draws.reshape(-1),
            self.min_range_m,
            self.max_range_m,
            self.dropout_prob,
        )
        return noisy


@functools.cache
def _corrupt_kernel() -> Callable[..., None]:
    """The compiled pass of :meth:`LidarSpec.corrupt`, imported on first use: importing
    :mod:`worlds` does not import numba."""
    from worlds._lidar_noise import corrupt_kernel

    return corrupt_kernel


@dataclass(frozen=True, eq=False)
class Scan:
    """One 2D lidar scan.

    Args:
        ranges_m: ``(B,)`` ranges; ``inf`` no return, ``nan`` dropped.
        angles_rad: ``(B,)`` beam angles in the sensor frame.
        pose_world: ``(3,)`` pose the scan was taken at, the lidar's (ground truth in
            simulation, the robot's pose composed with ``LidarSpec.mount``; the corrected
            pose for logs), or ``None`` when unknown.
        stamp_s: Time stamp in seconds.
    """

    ranges_m: NDArray[np.float64]
    angles_rad: NDArray[np.float64]
    pose_world: NDArray[np.float64] | None = None
    stamp_s: float = 0.0

    @classmethod
    def unchecked(
        cls,
        ranges_m: NDArray[np.float64],
        angles_rad: NDArray[np.float64],
        pose_world: NDArray[np.float64] | None,
        stamp_s: float,
    ) -> Scan:
        """A scan of arrays the caller has made right, kept as they are: no checks, no copies.

        For trusted producers (a simulator's scan, every control period); everyone else
        uses the checking constructor.

        Args:
            ranges_m: ``(B,)`` float64 ranges, read-only, owned by the scan from now on.
            angles_rad: ``(B,)`` float64 finite beam angles, read-only.
            pose_world: ``(3,)`` float64 pose with a wrapped yaw, read-only, or ``None``.
            stamp_s: Time stamp in seconds.
        """
        scan = object.__new__(cls)
        scan.__dict__.update(
            ranges_m=ranges_m, angles_rad=angles_rad, pose_world=pose_world, stamp_s=stamp_s
        )
        return scan

    def __post_init__(self) -> None:
        ranges = np.array(self.ranges_m, dtype=float)
        angles = np.array(self.angles_rad, dtype=float)
        if ranges.ndim != 1 or ranges.shape != angles.shape:
            raise InputError(
                f"ranges {ranges.shape} and angles {angles.shape} must be equal 1-D shapes",
                field="scan.ranges_m",
            )
        if not np.all(np.isfinite(angles)):
            raise InputError("beam angles must be finite", field="scan.angles_rad")
        ranges.setflags(write=False)
        angles.setflags(write=False)
        object.__setattr__(self, "ranges_m", ranges)
        object.__setattr__(self, "angles_rad", angles)
        if self.pose_world is not None:
            try:
                pose = as_poses(self.pose_world).reshape(3).copy()
            except ValueError as exc:
                raise InputError(str(exc), field="scan.pose_world") from None
            pose.setflags(write=False)
            object.__setattr__(self, "pose_world", pose)

    @property
    def valid(self) -> NDArray[np.bool_]:
        """``(B,)`` mask of beams with a finite return."""
        return np.isfinite(self.ranges_m)

    def points(self) -> NDArray[np.float64]:
        """End points of the valid beams in the sensor frame, ``(M, 2)`` metres."""
        ok = self.valid
        r, a = self.ranges_m[ok], self.angles_rad[ok]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)

    def points_world(self) -> NDArray[np.float64]:
        """End points of the valid beams in the world frame, ``(M, 2)`` metres."""
        if self.pose_world is None:
            raise InputError("this scan has no pose", field="scan.pose_world")
        return transform_points(self.pose_world, self.points())
