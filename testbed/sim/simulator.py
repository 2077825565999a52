"""A kinematic PyBullet simulator: a disc robot, exact unicycle motion, lidar, noisy odometry.

Each :class:`Simulator` owns its PyBullet clients in ``DIRECT`` mode and nothing is
shared between instances, so several simulators can live in one process. The world is
built twice, once per job, each in a client of its own:

- **ray targets** (the ``pybullet`` lidar backend only): the side faces of every box as one
  static triangle mesh, except the boxes of a map's unknown space (kind ``unknown``),
  which are solids only. Bullet ray-casts triangles exactly; ray casts against
  ``GEOM_BOX`` bodies go through a GJK convex cast whose range error reaches several
  millimetres. Alone in their client, the rays' broadphase meets nothing but the mesh
  (with the solids beside it, a scan cost half as much again, for the same hits).
- **solids**: one static ``GEOM_BOX`` body per box with zero collision margin, so the
  disc-to-box distance from ``getClosestPoints`` is exact at corners too (Bullet's default
  0.04 m margin rounds box corners). Solids are what the robot collides with, beside the
  robot's own body.

The robot is moved kinematically (``resetBasePositionAndOrientation``, when
:attr:`Simulator.client_id` is read: nothing the simulator computes reads the body); the
physics is never stepped. Collisions are found with ``getClosestPoints`` against the few
boxes whose bounding boxes a compiled broadphase picks out, except where the exact
distance to every box proves the disc clear (:mod:`testbed.sim.clearance`): Bullet's
answer there would be "no contact", so a step in open space costs no query at all.

Actors (people, forklifts; :mod:`testbed.sim.actor_scene`) move after the robot each
step; the live scan sees them, the robot stops at them as at a wall, and
:meth:`Simulator.expected_ranges` and :meth:`Simulator.in_collision` stay static.

Odometry follows the odometry motion model of Thrun, Burgard and Fox, *Probabilistic
Robotics*, section 5.4 (``sample_motion_model_odometry``): the true increment
``(rot1, trans, rot2)`` of every step is corrupted and accumulated onto the odometry pose,
so odometry drifts as wheel encoders do.
"""

from __future__ import annotations

import math
import weakref
from types import TracebackType

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray

from testbed.sim.actor_scene import FORKLIFT, ActorScene
from testbed.sim.actors import Actors
from testbed.sim.bodies import (
    RayCasts,
    add_box_mesh,
    add_robot_body,
    add_solid_boxes,
    disconnect,
    near_boxes,
    yaw_quaternion,
)
from testbed.sim.clearance import CLEARANCE_MARGIN_M, box_clearance, box_clearances, box_frames
from testbed.sim.grid_lidar import GridLidar
from testbed.sim.motion import OdometryNoise, apply_increment, arc_increment, arc_points
from testbed.sim.records import (
    ActorFrame,
    SimulatorClosedError,
    StepResult,
    as_pose_array,
    read_only,
    spawn_rngs,
)
from worlds.errors import InputError
from worlds.lidar import LidarSpec, Scan
from worlds.records import frozen_array
from worlds.robot import RobotSpec
from worlds.se2 import compose, wrap_scalar
from worlds.world import UNKNOWN_KIND, World, boxes_contain

# Touching is not a collision; 1 nm absorbs rounding in Bullet's distance queries.
CONTACT_TOLERANCE_M = 1e-9

# A step's arc is checked for collisions at centres this fraction of the robot radius
# apart, so no obstacle, however thin, can be jumped over in one step.
ARC_CHECK_SPACING_RADII = 0.5

# Poses per chunk in the numpy broadphase of :meth:`Simulator.in_collision`; bounds the
# (poses, boxes) mask at a few megabytes.
BROADPHASE_CHUNK_POSES = 4096


class Simulator:
    """A disc robot in a :class:`~worlds.world.World`, simulated with PyBullet.

    Use as a context manager or call :meth:`close`; a simulator that is garbage
    collected releases its client too. Call :meth:`reset` before :meth:`step` or
    :meth:`scan`; :meth:`expected_ranges` and :meth:`in_collision` work at any time.

    The world's bounds are not walls: worlds that need walls include them as boxes.

    Args:
        world: The world; every obstacle becomes a static box of height
            ``world.wall_height_m``.
        lidar: The lidar, mounted at the robot's centre at ``robot.lidar_height_m``.
        robot: Footprint and sensor mount.
        odometry: Odometry noise.
        seed: Seeds two independent streams (lidar noise, odometry noise); the same seed
            and the same commands give bit-identical scans and odometry.
        actors: People and forklifts moving in the world (reset with the robot).
    """

    def __init__(
        self,
        world: World,
        lidar: LidarSpec | None = None,
        robot: RobotSpec | None = None,
        odometry: OdometryNoise | None = None,
        seed: int = 0,
        actors: Actors | None = None,
    ) -> None:
        self.world = world
        self.lidar = LidarSpec() if lidar is None else lidar
        self.robot = RobotSpec() if robot is None else robot
        self.odometry = OdometryNoise() if odometry is None else odometry
        if not self.robot.lidar_height_m < world.wall_height_m:
            raise InputError(
                f"lidar at {self.robot.lidar_height_m} m would scan over the "
                f"{world.wall_height_m} m walls of world {world.name!r}",
                field="robot.lidar_height_m",
                hint="lower the lidar or raise the world's wall_height_m",
            )
        self._lidar_rng, self._odom_rng = spawn_rngs(seed)
        self._angles = frozen_array(self.lidar.angles())
        self._boxes = world.box_array()
        self._frames = box_frames(self._boxes)
        grid_backend = self.lidar.backend != "pybullet"
        self._grid_lidar = GridLidar(world, self.lidar) if grid_backend else None
        self._pose: tuple[float, float, float] | None = None
        # The pose the robot's body was last put at (see client_id).
        self._body_pose: tuple[float, float, float] | None = None
        self._odom: tuple[float, float, float] | None = None
        self._scene = None
        if actors is not None:
            self._scene = ActorScene(actors, self.robot.radius_m, world.wall_height_m)

        self._cids: list[int] = []
        self._finalizer = weakref.finalize(self, disconnect, self._cids)
        try:
            self._cid: int | None = self._connect()
            # The ray targets' client; -1 without a PyBullet lidar or without a ray target.
            self._ray_cid = -1
            self._build_world()
            if self._scene is not None and not grid_backend and self._ray_cid < 0:
                self._ray_cid = self._connect()  # the actors' bodies need a ray client
            self._build_robot()
        except BaseException:
            self.close()
            raise
        self._rays = (
            None
            if self._ray_cid < 0
            else RayCasts(
                self._ray_cid, self._angles, self.lidar.max_range_m, self.robot.lidar_height_m
            )
        )

    def _connect(self) -> int:
        """A new ``DIRECT`` client, released with this simulator."""
        cid = p.connect(p.DIRECT)
        if cid < 0:
            raise RuntimeError("could not start a PyBullet DIRECT client")
        self._cids.append(cid)
        return cid

    # ----------------------------------------------------------------- construction

    def _build_world(self) -> None:
        cid = self._cid
        height = self.world.wall_height_m
        self._solid_ids = np.zeros(0, dtype=np.int64)
        # Broadphase boxes: each obstacle's axis-aligned bounds grown by the robot radius.
        self._reach_lo = np.zeros((0, 2))
        self._reach_hi = np.zeros((0, 2))
        if len(self._boxes) == 0:
            return
        corners = np.stack([b.corners() for b in self.world.obstacles])  # (K, 4, 2)
        # A map's unknown space is solid but no ray target: the lidar sees what the map knows.
        seen = np.array([b.kind != UNKNOWN_KIND for b in self.world.obstacles])
        if seen.any() and self._grid_lidar is None:
            self._ray_cid = self._build_ray_targets(corners[seen], height)

        self._solid_ids = add_solid_boxes(cid, self.world.obstacles, height)
        r = self.robot.radius_m
        self._reach_lo = corners.min(axis=1) - r
        self._reach_hi = corners.max(axis=1) + r

    def _build_ray_targets(self, corners: NDArray[np.float64], height_m: float) -> int:
        """The ray-target mesh of ``(K, 4, 2)`` box corners in a client of its own; returns
        that client."""
        cid = self._connect()
        add_box_mesh(cid, corners, height_m)
        return cid

    def _build_robot(self) -> None:
        self._robot_shape, self._robot_id = add_robot_body(
            self._cid, self.robot.radius_m, self.robot.height_m
        )

    # ------------------------------------------------------------------- life cycle

    @property
    def client_id(self) -> int:
        """The PyBullet client id (for inspection; do not disconnect it yourself). Reading it
        puts the robot's body at the current true pose: read it again after moving."""
        cid = self._client()
        if self._body_pose is not self._pose:
            pose = self._body_pose = self._pose
            p.resetBasePositionAndOrientation(
                self._robot_id,
                [pose[0], pose[1], self.robot.height_m / 2.0],
                yaw_quaternion(pose[2]),
                physicsClientId=cid,
            )
        return cid

    @property
    def closed(self) -> bool:
        return self._cid is None

    def close(self) -> None:
        """Release the PyBullet clients. Calling it again does nothing."""
        self._cid = None
        self._finalizer()

    def __enter__(self) -> Simulator:
        self._client()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _client(self) -> int:
        if self._cid is None:
            raise SimulatorClosedError("this Simulator is closed; create a new one")
        return self._cid

    def _require_reset(self) -> tuple[float, float, float]:
        self._client()
        if self._pose is None:
            raise RuntimeError("call Simulator.reset(pose) before step() or scan()")
        return self._pose

    # ---------------------------------------------------------------------- driving

    def reset(self, pose: ArrayLike, seed: int | None = None) -> NDArray[np.float64]:
        """Place the robot and restart odometry at that pose.

        Args:
            pose: ``(3,)`` world pose ``(x, y, yaw)``; the centre must lie inside the
                bounds and the disc must not overlap an obstacle.
            seed: When given, restart both noise streams from this seed.

        Returns:
            The ``(3,)`` pose placed (yaw wrapped to (-pi, pi]).

        Raises:
            InputError: The pose is malformed, not finite, outside the bounds or in
                collision.
        """
        x, y, yaw = self._free_pose(pose)
        if seed is not None:
            self._lidar_rng, self._odom_rng = spawn_rngs(seed)
        self._pose = (x, y, yaw)
        self._odom = self._pose
        if self._scene is not None:
            self._scene.reset((x, y), seed)
        return self.pose

    def teleport(self, pose: ArrayLike) -> NDArray[np.float64]:
        """Kidnap the robot: move it to a pose while the odometry notices nothing.

        Args:
            pose: ``(3,)`` world pose, checked as in :meth:`reset`.

        Returns:
            The ``(3,)`` pose placed.
        """
        self._require_reset()
        self._pose = self._free_pose(pose)
        return self.pose

    def _free_pose(self, pose: ArrayLike) -> tuple[float, float, float]:
        """A validated pose: inside the bounds, disc clear of obstacles, yaw wrapped."""
        self._client()
        q = as_pose_array(pose, "pose").reshape(-1, 3)
        if q.shape[0] != 1:
            raise InputError(f"expected one pose (3,), got shape {np.shape(pose)}", field="pose")
        x, y, yaw = (float(v) for v in q[0])
        x0, y0, x1, y1 = self.world.bounds
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            raise InputError(
                f"pose ({x:g}, {y:g}) lies outside the bounds {self.world.bounds}",
                field="pose",
            )
        if self._discs_collide(np.array([[x, y]]))[0]:
            raise InputError(
                f"a robot of radius {self.robot.radius_m} m at ({x:g}, {y:g}) overlaps an obstacle",
                field="pose",
                hint="choose a pose in free space (see Simulator.in_collision)",
            )
        return x, y, wrap_scalar(yaw)

    def step(self, v_mps: float, w_radps: float, dt_s: float) -> StepResult:
        """Drive with constant speed and turn rate for ``dt_s``, on the exact arc.

        Args:
            v_mps: Forward speed (m/s); negative reverses.
            w_radps: Turn rate (rad/s), counter-clockwise positive.
            dt_s: Duration (s), positive.

        Returns:
            The new true and odometry poses, and whether the motion was blocked. A
            blocked motion (any point of the arc in collision, with an obstacle or an
            actor) leaves the robot and its odometry where they were; a forklift that runs
            into the robot after it moved counts as a collision too (``contact`` says
            which actor; ``person_on_robot``, a person who walked into it, is not one).
        """
        pose = self._require_reset()
        if not (math.isfinite(v_mps) and math.isfinite(w_radps)):
            raise InputError(f"command ({v_mps!r}, {w_radps!r}) is not finite", field="command")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise InputError(f"must be positive, got {dt_s!r}", field="dt_s")
        rot1, trans, rot2 = arc_increment(v_mps, w_radps, dt_s)
        new_pose = apply_increment(pose, rot1, trans, rot2)
        blocked = self._arc_collides(pose, v_mps, w_radps, dt_s)
        contact = ""
        if self._scene is not None:
            n = self._arc_check_count(abs(v_mps) * dt_s)
            blocked, contact = self._scene.advance(
                blocked, pose, new_pose, (v_mps, w_radps), dt_s, n
            )
        if blocked:
            return StepResult(read_only(pose), read_only(self._odom), True, contact)
        self._pose = new_pose
        # The odometry model: the encoders see the true increment, corrupted.
        s1, st, s2 = self.odometry.stds(rot1, trans, rot2)
        e1, et, e2 = self._odom_rng.standard_normal(3).tolist()
        self._odom = apply_increment(self._odom, rot1 - s1 * e1, trans - st * et, rot2 - s2 * e2)
        return StepResult(read_only(new_pose), read_only(self._odom), contact == FORKLIFT, contact)

    @property
    def actors(self) -> ActorFrame | None:
        """Where the actors are now (``None`` without actors)."""
        return None if self._scene is None else self._scene.frame

    @property
    def pose(self) -> NDArray[np.float64]:
        """The true pose, ``(3,)`` world frame (a copy)."""
        return np.array(self._require_reset())

    @property
    def odom_pose(self) -> NDArray[np.float64]:
        """The odometry pose, ``(3,)`` odometry frame (a copy)."""
        self._require_reset()
        return np.array(self._odom)

    def _arc_check_count(self, arc_m: float) -> int:
        """Points checked on an arc of ``arc_m``: :data:`ARC_CHECK_SPACING_RADII` apart."""
        return max(1, math.ceil(arc_m / (ARC_CHECK_SPACING_RADII * self.robot.radius_m)))

    def _arc_collides(
        self, pose: tuple[float, float, float], v_mps: float, w_radps: float, dt_s: float
    ) -> bool:
        """Whether the disc hits an obstacle anywhere on the arc (end point included)."""
        arc_m = abs(v_mps) * dt_s
        # Every point of the arc lies within its length of the start.
        reach_m = self.robot.radius_m + CLEARANCE_MARGIN_M + arc_m
        if box_clearance(pose[0], pose[1], self._frames) > reach_m:
            return False
        xy = arc_points(pose, v_mps, w_radps, dt_s, self._arc_check_count(arc_m))
        # Far end first: it is where a blocked motion is usually blocked.
        return bool(self._discs_collide(xy[::-1], stop_at_first=True).any())

    # ------------------------------------------------------------------- collisions

    def in_collision(self, poses: ArrayLike) -> NDArray[np.bool_]:
        """Whether the robot's disc overlaps an obstacle at each pose.

        Args:
            poses: ``(N, 3)`` (or ``(3,)``) world poses; yaw does not matter for a disc.

        Returns:
            ``(N,)`` bool, true where the disc overlaps a box (touching is free). Poses
            outside the bounds are judged against the obstacles only.
        """
        self._client()
        q = as_pose_array(poses, "poses").reshape(-1, 3)
        out = np.zeros(len(q), dtype=bool)
        for i in range(0, len(q), BROADPHASE_CHUNK_POSES):
            out[i : i + BROADPHASE_CHUNK_POSES] = self._discs_collide(
                q[i : i + BROADPHASE_CHUNK_POSES, :2]
            )
        return out

    def _discs_collide(
        self, xy: NDArray[np.float64], stop_at_first: bool = False
    ) -> NDArray[np.bool_]:
        """Disc-vs-boxes test for ``(M, 2)`` centres: numpy broadphase, Bullet narrowphase."""
        hit = np.zeros(len(xy), dtype=bool)
        if len(self._solid_ids) == 0:
            return hit
        xy = np.ascontiguousarray(xy)
        rows, cols = near_boxes(xy, self._reach_lo, self._reach_hi)
        if not rows:
            return hit
        unsure = box_clearances(xy, self._frames) <= self.robot.radius_m + CLEARANCE_MARGIN_M
        z = self.robot.height_m / 2.0
        for m, k in zip(rows, cols, strict=True):
            if hit[m] or not unsure[m]:
                continue
            points = p.getClosestPoints(
                bodyA=-1,
                bodyB=int(self._solid_ids[k]),
                distance=0.0,
                collisionShapeA=self._robot_shape,
                collisionShapePositionA=[float(xy[m, 0]), float(xy[m, 1]), z],
                physicsClientId=self._cid,
            )
            # Field 8 of a closest-point record is the signed distance (negative inside).
            hit[m] = any(pt[8] < -CONTACT_TOLERANCE_M for pt in points)
            if hit[m] and stop_at_first:
                break
        return hit

    # ----------------------------------------------------------------------- sensing

    def scan(self, stamp_s: float = 0.0) -> Scan:
        """A noisy lidar scan from the current true pose.

        Args:
            stamp_s: Time stamp to put on the scan (s).

        Returns:
            A :class:`~worlds.lidar.Scan` in the lidar's frame, with ``pose_world`` the
            lidar's true pose (the robot's when it is not mounted); noise,
            no-returns (``inf``) and dropouts (``nan``) as ``lidar.corrupt`` makes them.
        """
        pose = self._require_reset()
        if self.lidar.mounted:  # cast from the lidar, where the mount puts it on the robot
            pose = tuple(float(v) for v in compose(pose, self.lidar.mount).reshape(3))
        # The robot's disc, and the lidar on it, is clear of every box: no inside test.
        ranges = self.lidar.corrupt(self._cast_one(pose), self._lidar_rng)
        ranges.setflags(write=False)
        return Scan.unchecked(ranges, self._angles, read_only(pose), float(stamp_s))

    def _cast_one(self, pose: tuple[float, float, float]) -> NDArray[np.float64]:
        """``(B,)`` :meth:`_cast` ranges of one pose."""
        scene = self._scene
        if self._grid_lidar is not None:
            ranges = self._grid_lidar.scan_ranges(*pose)
            if scene is None:
                return ranges
            return np.minimum(ranges, scene.cast(pose, self._angles, self.lidar.max_range_m))
        if self._rays is None:
            return np.full(len(self._angles), np.inf)
        if scene is not None:
            scene.sync_bodies(self._ray_cid)
        return self._rays.cast_one(*pose, see_actors=scene is not None)

    def expected_ranges(self, poses: ArrayLike, num_threads: int = 1) -> NDArray[np.float64]:
        """Exact, noise-free lidar ranges for many poses at once.

        Beams start at the pose's centre at the lidar height and are cast against the
        obstacles only (never the robot's own body, wherever it is): with the ``pybullet``
        backend against the boxes, with ``grid`` and ``table`` against the rasterised
        world (:class:`~testbed.sim.grid_lidar.GridLidar`).

        Args:
            poses: ``(N, 3)`` (or ``(3,)``) world poses of the robot.
            num_threads: ``rayTestBatch``'s ``numThreads`` (1 single core, 0 Bullet's
                choice; grid backends ignore it). Results do not depend on it.

        Returns:
            ``(N, B)`` ranges in metres, ``B = lidar.beams``; ``inf`` where nothing is
            within ``lidar.max_range_m``; ``0`` for every beam of a pose whose centre lies
            inside an obstacle (the beam starts inside a solid). Beams that graze a box
            corner by less than about 0.3 mm may count as hits (Bullet's edge tolerance).
        """
        self._client()
        q = as_pose_array(poses, "poses").reshape(-1, 3)
        ranges = self._cast(q, num_threads)
        ranges[boxes_contain(self._boxes, q[:, :2]).any(axis=0)] = 0.0
        return ranges

    def _cast(self, q: NDArray[np.float64], num_threads: int) -> NDArray[np.float64]:
        """:meth:`expected_ranges` of valid ``(N, 3)`` poses, before the inside test."""
        if self._grid_lidar is not None:
            return self._grid_lidar.expected_ranges(q)
        if self._rays is None:
            return np.full((len(q), len(self._angles)), np.inf)
        return self._rays.cast(q, num_threads)
