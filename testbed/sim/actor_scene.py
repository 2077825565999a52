"""The actors inside the simulator: what the live scan sees of them and what the robot hits.

:class:`ActorScene` sits between a :class:`~testbed.sim.simulator.Simulator` and its
:class:`~testbed.sim.actors.Actors`. It steps them after the robot moved, tells the
simulator whether the robot's arc runs into one (a person or a forklift: the robot stops
as at a wall), whether a forklift ran into the robot (forklifts never yield), and adds
them to the live scan: the ``grid`` and ``table`` lidars cast analytically against the
discs and boxes (:func:`~testbed.sim.actor_geometry.cast_shapes`) and keep the nearer of
that and the static hit; the ``pybullet`` lidar moves one body per actor
(:class:`~testbed.sim.bodies.ActorBodies`) and casts against mesh and bodies together.
Both then go through the same noise (``lidar.corrupt``). The localiser's map, the expected
ranges and the collision checks against the world stay static.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from testbed.sim.actor_geometry import cast_shapes, discs_approach, discs_overlap_box
from testbed.sim.actors import Actors
from testbed.sim.motion import arc_points
from testbed.sim.records import ActorFrame

# What the robot touched: it ran into a person, a forklift ran into it (or it into one), a
# person walked into it.
PERSON = "person"
FORKLIFT = "forklift"
PERSON_ON_ROBOT = "person_on_robot"
# The contacts that are the robot's collisions (a run ends ``collided_<contact>``).
COLLISIONS = (PERSON, FORKLIFT)
# A person within this of the robot (discs apart, m) touches it: HuNavSim's collision
# distance (hunav_evaluator: centre distance minus radii below 0.02 m).
TOUCH_M = 0.02


class ActorScene:
    """Actors stepped with a simulator's robot.

    Args:
        actors: The actors (a :class:`~testbed.sim.actors.Crowd` or any
            :class:`~testbed.sim.actors.Actors`).
        robot_radius_m: The robot's disc.
        body_height_m: Height of the actors' PyBullet bodies (m).
    """

    def __init__(self, actors: Actors, robot_radius_m: float, body_height_m: float) -> None:
        self.actors = actors
        self._radius = robot_radius_m
        self._height = body_height_m
        self._bodies = None
        self.frame: ActorFrame | None = None

    def reset(self, robot_xy: tuple[float, float], seed: int | None) -> ActorFrame:
        """Place the actors for a new run."""
        self.frame = self.actors.reset(np.array(robot_xy), seed)
        return self.frame

    def blocking(self, start: NDArray[np.float64], centres: NDArray[np.float64]) -> str:
        """Whether the robot's disc moving from ``(2,)`` ``start`` through ``(M, 2)`` centres
        runs into a person (overlaps one nearer than at ``start``: a person who walked onto
        the robot does not hold it) or overlaps a forklift: ``person``, ``forklift`` or
        ``""``."""
        f = self.frame
        if discs_approach(start, centres, self._radius, f.people_xy, f.people_radius_m):
            return PERSON
        radii = np.full(len(centres), self._radius)
        if discs_overlap_box(centres, radii, f.forklifts).any():
            return FORKLIFT
        return ""

    def advance(
        self,
        blocked: bool,
        pose: tuple[float, float, float],
        new_pose: tuple[float, float, float],
        command: tuple[float, float],
        dt_s: float,
        n_checks: int,
    ) -> tuple[bool, str]:
        """One simulator step among the actors: whether the robot's arc from ``pose`` under
        ``command`` ``(v, w)`` is blocked (``blocked``: by an obstacle; else by an actor at
        one of ``n_checks`` points of the arc; a robot that does not drive, ``v = 0``, runs
        into nobody), and the actor touched (a forklift that ran
        into the robot first, then the robot's own contact, then a person who walked into
        it); the actors move on meanwhile, with the robot at ``pose`` if blocked, else at
        ``new_pose``."""
        contact = ""
        if not blocked and command[0] != 0.0:  # turning on the spot moves no part of the disc
            centres = arc_points(pose, *command, dt_s, n_checks)
            contact = self.blocking(np.array(pose[:2]), centres)
            blocked = bool(contact)
        end = pose if blocked else new_pose
        moved = self.step(dt_s, pose[:2], end[:2])
        return blocked, (moved if moved == FORKLIFT else contact or moved)

    def step(self, dt_s: float, old_xy: tuple[float, float], new_xy: tuple[float, float]) -> str:
        """Move the actors on with the robot gone from ``old_xy`` to ``new_xy``; returns
        ``forklift`` when a forklift now overlaps the robot (it ran into it),
        ``person_on_robot`` when a person came within :data:`TOUCH_M` of it by walking
        nearer (the robot standing at ``new_xy``), else ``""``."""
        here = np.array(new_xy)
        vel = (here - np.array(old_xy)) / dt_s
        before = self._gaps(here)
        self.frame = self.actors.step(dt_s, here, vel)
        radii = np.full(1, self._radius)
        if discs_overlap_box(here[None, :], radii, self.frame.forklifts)[0]:
            return FORKLIFT
        after = self._gaps(here)
        if before.shape != after.shape:  # the actors' count changed: all of them new
            before = np.full(after.shape, np.inf)
        walked_in = (after < TOUCH_M) & (after < before)  # NaN (absent): never
        return PERSON_ON_ROBOT if walked_in.any() else ""

    def _gaps(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(P,)`` distance (m) between the robot's disc at ``xy`` and each person's."""
        f = self.frame
        d = np.hypot(f.people_xy[:, 0] - xy[0], f.people_xy[:, 1] - xy[1])
        return d - f.people_radius_m - self._radius

    def cast(
        self, pose: tuple[float, float, float], angles_rad: NDArray[np.float64], max_range_m: float
    ) -> NDArray[np.float64]:
        """``(B,)`` exact ranges from ``pose`` to the actors alone (``inf``: none in range)."""
        f = self.frame
        return cast_shapes(
            pose, angles_rad, f.people_xy, f.people_radius_m, f.forklifts, max_range_m
        )

    def sync_bodies(self, cid: int) -> None:
        """Put the PyBullet bodies of client ``cid`` where the actors are (made at first use,
        and again when the counts change)."""
        from testbed.sim.bodies import ActorBodies

        f = self.frame
        if self._bodies is None or not self._bodies.fits(len(f.people_xy), len(f.forklifts)):
            if self._bodies is not None:
                self._bodies.remove()
            self._bodies = ActorBodies(cid, f.people_radius_m, f.forklifts[:, 3:5], self._height)
        self._bodies.move(f.people_xy, f.forklifts)
