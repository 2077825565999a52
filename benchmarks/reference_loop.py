"""Today's closed loop (before issue 18), kept here as the baseline of the benchmarks.

The pieces of the loop that issue 18 made lean, as they were: the simulator
(:class:`TodaySimulator`: the PyBullet lidar's ray-target mesh, caps included, in the
client of the solid boxes, a scan cast through the general batch path and corrupted in
numpy into a checking :class:`~worlds.lidar.Scan`; the collision broadphase in numpy with
Bullet asked about every pair; the robot's body moved every step; step results through
``frozen_array``), the pure-pursuit follower (:class:`TodayPurePursuit`: numpy on
the few segments of its window) and the pose algebra of the carried estimate
(:func:`compose`, :func:`relative`: numpy on single poses).
:func:`today_loop` swaps them, with ``reference_mcl.TodayMCL``, into the experiment runner.
The numbers are the same (the library's speed-ups keep them bit for bit); only the time
differs. Not library code: benchmarks import it to measure "today's" loop in the same run.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import numpy as np
import pybullet as p
from numpy.typing import ArrayLike, NDArray
from reference_mcl import TodayMCL

import testbed.experiments.runner
import testbed.localisation.protocol
import testbed.sim.simulator
from testbed.control.pure_pursuit import MIN_LOOKAHEAD_DISTANCE_M, Command, PurePursuit, _as_pose
from testbed.sim.bodies import RAY_BATCH_SIZE, RAY_OWN_GROUP, RAY_TARGET_GROUP, yaw_quaternion
from testbed.sim.motion import apply_increment, arc_increment
from testbed.sim.simulator import (
    ARC_CHECK_SPACING_RADII,
    CONTACT_TOLERANCE_M,
    Simulator,
    StepResult,
)
from worlds.errors import InputError
from worlds.lidar import LidarSpec, Scan
from worlds.records import frozen_array
from worlds.se2 import wrap_angle


def add_box_mesh(cid: int, corners: NDArray[np.float64], height_m: float) -> int:
    """The ray-target mesh before issue 18: side faces and caps of every box."""
    k = len(corners)
    bottom = np.concatenate([corners, np.zeros((k, 4, 1))], axis=2)
    top = np.concatenate([corners, np.full((k, 4, 1), height_m)], axis=2)
    vertices = np.concatenate([bottom, top], axis=1)
    sides = [(i, (i + 1) % 4, 4 + (i + 1) % 4, i, 4 + (i + 1) % 4, 4 + i) for i in range(4)]
    caps = [(0, 2, 1, 0, 3, 2), (4, 5, 6, 4, 6, 7)]
    local = np.array(sides + caps).reshape(-1)
    indices = (local[None, :] + 8 * np.arange(k)[:, None]).reshape(-1)
    shape = p.createCollisionShape(
        p.GEOM_MESH,
        vertices=vertices.reshape(-1, 3).tolist(),
        indices=indices.tolist(),
        physicsClientId=cid,
    )
    body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape, physicsClientId=cid)
    p.setCollisionFilterGroupMask(body, -1, RAY_TARGET_GROUP, RAY_OWN_GROUP, physicsClientId=cid)
    return body


def corrupt(lidar: LidarSpec, true_ranges_m: ArrayLike, rng: np.random.Generator):
    """``LidarSpec.corrupt`` before issue 18: the same draws and numbers, in numpy."""
    r = np.asarray(true_ranges_m, dtype=float)
    noisy = r + rng.normal(0.0, lidar.range_noise_std_m, size=r.shape)
    noisy = np.where((noisy < lidar.min_range_m) | (noisy > lidar.max_range_m), np.inf, noisy)
    noisy = np.where(np.isfinite(r), noisy, np.inf)
    dropped = rng.random(r.shape) < lidar.dropout_prob
    return np.where(dropped, np.nan, noisy)


class TodaySimulator(Simulator):
    """The simulator as before issue 18 (grid backends unchanged; see the module
    docstring)."""

    def _build_ray_targets(self, corners: NDArray[np.float64], height_m: float) -> int:
        """The mesh among the solids, in the one client, instead of a client of its own."""
        add_box_mesh(self._cid, corners, height_m)
        return self._cid

    def _discs_collide(
        self, xy: NDArray[np.float64], stop_at_first: bool = False
    ) -> NDArray[np.bool_]:
        """Disc-vs-boxes test for ``(M, 2)`` centres: numpy broadphase, Bullet narrowphase."""
        hit = np.zeros(len(xy), dtype=bool)
        if len(self._solid_ids) == 0:
            return hit
        near = np.all(
            (xy[:, None, :] >= self._reach_lo[None]) & (xy[:, None, :] <= self._reach_hi[None]),
            axis=2,
        )  # (M, K)
        rows, cols = np.nonzero(near)
        z = self.robot.height_m / 2.0
        for m, k in zip(rows.tolist(), cols.tolist(), strict=True):
            if hit[m]:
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

    def _place(self, pose: tuple[float, float, float]) -> None:
        self._pose = pose
        p.resetBasePositionAndOrientation(
            self._robot_id,
            [pose[0], pose[1], self.robot.height_m / 2.0],
            yaw_quaternion(pose[2]),
            physicsClientId=self._cid,
        )

    def reset(self, pose: ArrayLike, seed: int | None = None) -> NDArray[np.float64]:
        placed = super().reset(pose, seed)
        self._place(self._pose)
        return placed

    def step(self, v_mps: float, w_radps: float, dt_s: float) -> StepResult:
        pose = self._require_reset()
        if not (math.isfinite(v_mps) and math.isfinite(w_radps)):
            raise InputError(f"command ({v_mps!r}, {w_radps!r}) is not finite", field="command")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise InputError(f"must be positive, got {dt_s!r}", field="dt_s")
        rot1, trans, rot2 = arc_increment(v_mps, w_radps, dt_s)
        new_pose = apply_increment(pose, rot1, trans, rot2)
        if self._arc_collides(pose, v_mps, w_radps, dt_s):
            return StepResult(frozen_array(pose), frozen_array(self._odom), collided=True)
        self._place(new_pose)
        s1, st, s2 = self.odometry.stds(rot1, trans, rot2)
        e1, et, e2 = self._odom_rng.standard_normal(3).tolist()
        self._odom = apply_increment(self._odom, rot1 - s1 * e1, trans - st * et, rot2 - s2 * e2)
        return StepResult(frozen_array(new_pose), frozen_array(self._odom), collided=False)

    def _arc_collides(
        self, pose: tuple[float, float, float], v_mps: float, w_radps: float, dt_s: float
    ) -> bool:
        arc_m = abs(v_mps) * dt_s
        n = max(1, math.ceil(arc_m / (ARC_CHECK_SPACING_RADII * self.robot.radius_m)))
        xy = np.empty((n, 2))
        for i in range(n):
            rot1, trans, rot2 = arc_increment(v_mps, w_radps, dt_s * (i + 1) / n)
            xy[i] = apply_increment(pose, rot1, trans, rot2)[:2]
        return bool(self._discs_collide(xy[::-1], stop_at_first=True).any())

    def scan(self, stamp_s: float = 0.0) -> Scan:
        pose = self._require_reset()
        true_ranges = self._cast(np.array([pose]), num_threads=1)[0]
        ranges = corrupt(self.lidar, true_ranges, self._lidar_rng)
        return Scan(ranges, self._angles, pose_world=np.array(pose), stamp_s=stamp_s)

    def _cast(self, q: NDArray[np.float64], num_threads: int) -> NDArray[np.float64]:
        """:meth:`expected_ranges` of valid ``(N, 3)`` poses, before the inside test."""
        if self._grid_lidar is not None:
            return self._grid_lidar.expected_ranges(q)
        n_poses, n_beams = len(q), len(self._angles)
        n_rays = n_poses * n_beams
        max_range = self.lidar.max_range_m
        ranges = np.full(n_rays, np.inf)
        if self._ray_cid < 0 or n_rays == 0:
            return ranges.reshape(n_poses, n_beams)
        z = self.robot.lidar_height_m
        for start in range(0, n_rays, RAY_BATCH_SIZE):
            k = np.arange(start, min(start + RAY_BATCH_SIZE, n_rays))
            pose = q[k // n_beams]
            heading = pose[:, 2] + self._angles[k % n_beams]
            origin = np.column_stack([pose[:, 0], pose[:, 1], np.full(len(k), z)])
            end = origin.copy()
            end[:, 0] += max_range * np.cos(heading)
            end[:, 1] += max_range * np.sin(heading)
            results = p.rayTestBatch(
                origin,
                end,
                numThreads=num_threads,
                collisionFilterMask=RAY_TARGET_GROUP,
                physicsClientId=self._ray_cid,
            )
            if len(results) != len(k):
                raise RuntimeError(
                    f"rayTestBatch returned {len(results)} results for {len(k)} rays"
                )
            # Records (objectUniqueId, linkIndex, hitFraction, hitPosition, normal), transposed.
            hit_ids, _, fractions, _, _ = zip(*results, strict=True)
            hit_id = np.array(hit_ids, dtype=np.int64)
            fraction = np.array(fractions, dtype=float)
            ranges[k] = np.where(hit_id >= 0, fraction * max_range, np.inf)
        return ranges.reshape(n_poses, n_beams)


class TodayPurePursuit(PurePursuit):
    """The follower before issue 18: its projection in numpy."""

    def command(self, estimate_pose: ArrayLike, t_s: float) -> Command:
        """The velocity command for one pose estimate.

        Args:
            estimate_pose: ``(3,)`` estimated world pose ``(x, y, yaw)`` (m, m, rad).
            t_s: Time of the estimate (s); must not decrease between calls.

        Returns:
            The command; ``done`` or ``stuck`` come with ``v = w = 0``.
        """
        pose = _as_pose(estimate_pose)
        t_s = self._check_time(t_s)
        cfg = self.config
        # 1. Project on the path, forward of the last projection only.
        progress, cross_track = self._project(pose[:2])
        goal = self.path_xy[-1]
        remaining = self.length_m - progress
        to_goal = float(np.hypot(*(goal - pose[:2])))
        # 2. The pursued point, lookahead_m further along (the goal once that is closer).
        target = self._point_at(min(progress + cfg.lookahead_m, self.length_m))
        stuck = self._update_stuck(progress, t_s)
        done = to_goal <= cfg.goal_tolerance_m and remaining <= cfg.lookahead_m

        def make(v: float, w: float) -> Command:
            return Command(v, w, done, stuck and not done, progress, cross_track, target)

        if done or stuck:
            return make(0.0, 0.0)
        # 3. The pursued point in the robot frame.
        dx, dy = target - pose[:2]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        alpha = math.atan2(-s * dx + c * dy, c * dx + s * dy)
        distance = max(math.hypot(dx, dy), MIN_LOOKAHEAD_DISTANCE_M)
        if abs(alpha) > cfg.rotate_in_place_rad:
            return make(0.0, math.copysign(cfg.max_turn_radps, alpha))
        # 4. Curvature of the circle through the robot and the pursued point.
        kappa = 2.0 * math.sin(alpha) / distance
        # 5. Speed ramps down near the goal; the turn limit lowers it to keep kappa.
        ramp = min(1.0, remaining / cfg.slowdown_m)
        v = max(cfg.min_speed_mps, cfg.max_speed_mps * ramp)
        if abs(v * kappa) > cfg.max_turn_radps:
            v = cfg.max_turn_radps / abs(kappa)
        w = float(np.clip(v * kappa, -cfg.max_turn_radps, cfg.max_turn_radps))
        return make(v, w)

    def _project(self, xy: NDArray[np.float64]) -> tuple[float, float]:
        """Closest path point at or beyond the current progress, within the window.

        Updates the segment index and the progress; returns ``(progress_m, distance_m)``.
        """
        lo = self._segment
        reach = self._progress_m + self.config.projection_window_m
        hi = max(lo + 1, int(np.searchsorted(self._seg_arc, reach, side="right")))
        a, d, n = self._start[lo:hi], self._delta[lo:hi], self._seg_len[lo:hi]
        # Segment parameters below the current progress are out of bounds (no going back).
        t_min = np.clip((self._progress_m - self._seg_arc[lo:hi]) / n, 0.0, 1.0)
        t = np.clip(np.einsum("ij,ij->i", xy - a, d) / (n * n), t_min, 1.0)
        closest = a + t[:, None] * d
        dist = np.hypot(closest[:, 0] - xy[0], closest[:, 1] - xy[1])
        k = int(np.argmin(dist))
        self._segment = lo + k
        self._progress_m = max(self._progress_m, float(self._seg_arc[lo + k] + t[k] * n[k]))
        return self._progress_m, float(dist[k])

    def _point_at(self, arc_m: float) -> NDArray[np.float64]:
        """The ``(2,)`` path point at arc length ``arc_m`` (clamped to the path)."""
        i = int(np.clip(np.searchsorted(self._seg_arc, arc_m, side="right") - 1, 0, None))
        t = min(max((arc_m - self._seg_arc[i]) / self._seg_len[i], 0.0), 1.0)
        point = self._start[i] + t * self._delta[i]
        point.setflags(write=False)
        return point


def compose(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """``worlds.se2.compose`` before issue 18: numpy for single poses too."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(p: ArrayLike) -> NDArray[np.float64]:
    """``worlds.se2.inverse`` before issue 18: numpy for single poses too."""
    p = np.asarray(p, dtype=float)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    x = -c * p[..., 0] - s * p[..., 1]
    y = s * p[..., 0] - c * p[..., 1]
    return np.stack([x, y, wrap_angle(-p[..., 2])], axis=-1)


def relative(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """``worlds.se2.relative`` before issue 18."""
    return compose(inverse(a), b)


@contextlib.contextmanager
def today_loop() -> Iterator[None]:
    """The experiment runner with today's MCL, simulator, follower and pose algebra."""
    runner, protocol, sim = (
        testbed.experiments.runner,
        testbed.localisation.protocol,
        testbed.sim.simulator,
    )
    saved = (
        runner.MonteCarloLocalizer,
        runner.PurePursuit,
        sim.Simulator,
        protocol.compose,
        protocol.relative,
    )
    runner.MonteCarloLocalizer, runner.PurePursuit, sim.Simulator = (
        TodayMCL,
        TodayPurePursuit,
        TodaySimulator,
    )
    protocol.compose, protocol.relative = compose, relative
    try:
        yield
    finally:
        (
            runner.MonteCarloLocalizer,
            runner.PurePursuit,
            sim.Simulator,
            protocol.compose,
            protocol.relative,
        ) = saved
