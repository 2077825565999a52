"""What a :class:`~testbed.sim.simulator.Simulator` step returns, its error when closed,
and the small helpers its methods share: pose checks, read-only pose arrays, the noise
streams of a seed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError


class SimulatorClosedError(RuntimeError):
    """A :class:`Simulator` was used after :meth:`Simulator.close`."""


@dataclass(frozen=True)
class StepResult:
    """What one :meth:`Simulator.step` did.

    Args:
        pose_true: ``(3,)`` true pose after the step, world frame (m, m, rad).
        odom_pose: ``(3,)`` odometry pose after the step, in the odometry frame (which
            starts at the pose given to :meth:`Simulator.reset`).
        collided: True when the motion would have hit an obstacle or an actor; the robot
            then stayed where it was and odometry did not change. Also true when a
            forklift ran into the robot after it moved.
        contact: The actor touched: ``person`` (the robot ran into one), ``forklift``,
            ``person_on_robot`` (a person walked into the robot: counted, not a collision),
            or ``""`` (none, or a wall).
    """

    pose_true: NDArray[np.float64]
    odom_pose: NDArray[np.float64]
    collided: bool
    contact: str = ""


def read_only(values: tuple[float, ...]) -> NDArray[np.float64]:
    """A read-only float array of a tuple of floats (:func:`~worlds.records.frozen_array`
    without its dtype conversion)."""
    out = np.array(values)
    out.setflags(write=False)
    return out


def spawn_rngs(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Independent lidar and odometry streams from one seed."""
    lidar_seq, odom_seq = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(lidar_seq), np.random.default_rng(odom_seq)


def as_pose_array(poses: ArrayLike, field: str) -> NDArray[np.float64]:
    """Validate poses as a float array with a last axis of 3 and finite values."""
    try:
        q = np.asarray(poses, dtype=float)
    except (TypeError, ValueError):
        raise InputError("poses must be numbers (x, y, yaw)", field=field) from None
    if q.ndim == 0 or q.shape[-1] != 3:
        raise InputError(
            f"poses must have a last axis of size 3 (x, y, yaw), got shape {q.shape}",
            field=field,
        )
    if not np.all(np.isfinite(q)):
        raise InputError("poses contain NaN or infinite values", field=field)
    return q


@dataclass(frozen=True)
class ActorFrame:
    """Where the actors are at one instant (world frame).

    Args:
        people_xy: ``(P, 2)`` people's centres (m).
        people_vel: ``(P, 2)`` their velocities (m/s).
        people_radius_m: ``(P,)`` their radii (m).
        forklifts: ``(F, 5)`` forklift footprints ``[x, y, yaw, length, width]`` (m, rad).
    """

    people_xy: NDArray[np.float64]
    people_vel: NDArray[np.float64]
    people_radius_m: NDArray[np.float64]
    forklifts: NDArray[np.float64]

    @property
    def empty(self) -> bool:
        return len(self.people_xy) == 0 and len(self.forklifts) == 0


@dataclass(frozen=True)
class ActorTracks:
    """The actors over a run, one row per step of the run.

    Args:
        people_xy: ``(T, P, 2)`` people's centres (m); NaN where a person is absent.
        people_radius_m: ``(P,)`` their radii (m).
        forklifts: ``(T, F, 5)`` forklift footprints ``[x, y, yaw, length, width]``.
    """

    people_xy: NDArray[np.float64]
    people_radius_m: NDArray[np.float64]
    forklifts: NDArray[np.float64]

    ARRAYS = ("people_xy", "people_radius_m", "forklifts")

    @classmethod
    def stack(cls, frames: list[ActorFrame]) -> ActorTracks:
        """The tracks of a run's frames (the start's first)."""
        xy = np.array([f.people_xy for f in frames], dtype=float)
        boxes = np.array([f.forklifts for f in frames], dtype=float)
        n = len(frames)
        radius = frames[0].people_radius_m if frames else np.zeros(0)
        return cls(xy.reshape(n, -1, 2), np.array(radius, dtype=float), boxes.reshape(n, -1, 5))
