"""The PyBullet bodies of a world: one ray-target mesh and the rays cast on it
(:class:`RayCasts`), the actors' bodies (:class:`ActorBodies`), the collision groups, and
the collision broadphase.

Rays see only the mesh (:func:`add_box_mesh`) and, for the live scan, the actors; the
solid boxes and the robot sit in collision groups no ray mask names (see
:mod:`testbed.sim.simulator`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np
import pybullet as p
from numpy.typing import NDArray

from worlds.world import Box

# Collision groups. Rays are cast with a mask that sees only the ray-target mesh; the
# solids and the robot are in groups no ray mask names. A ray's own group is Bullet's
# DefaultFilter (1), so the mesh's mask must contain it for rays to hit the mesh.
RAY_TARGET_GROUP = 0b001
SOLID_GROUP = 0b010
ROBOT_GROUP = 0b100
RAY_OWN_GROUP = 0b001
# The actors' bodies, in the ray targets' client: the live scan's mask names them, the
# static casts' (expected ranges, the map's view) does not.
ACTOR_GROUP = 0b1000

# Where a body waits while absent (an actor) or before the first reset (the robot): below
# the floor, out of every ray's way (m).
PARKED_Z_M = -100.0

# rayTestBatch accepts at most 16,384 rays, but pybullet 3.2.7 returns an empty tuple for
# a numpy batch of exactly 16,384 and 16,383 results for such a list. Batches of 8,192
# are as fast per ray (measured) and well clear of that edge.
RAY_BATCH_SIZE = 8192


def yaw_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(0.5 * yaw_rad), math.cos(0.5 * yaw_rad))


def add_box_mesh(cid: int, corners: NDArray[np.float64], height_m: float) -> int:
    """One static triangle mesh with the side faces of every box; returns its id.

    No caps: the lidar's rays are horizontal, strictly between the floor and the top
    (``0 < lidar_height_m < wall_height_m``), so they never meet one, and a mesh without
    them is cast about 20 % faster with the same hits.

    Args:
        cid: PyBullet client.
        corners: ``(K, 4, 2)`` box corners, counter-clockwise, world metres.
        height_m: Extrusion height from the floor (m).
    """
    k = len(corners)
    bottom = np.concatenate([corners, np.zeros((k, 4, 1))], axis=2)
    top = np.concatenate([corners, np.full((k, 4, 1), height_m)], axis=2)
    vertices = np.concatenate([bottom, top], axis=1)  # (K, 8, 3): 0-3 bottom, 4-7 top
    sides = [(i, (i + 1) % 4, 4 + (i + 1) % 4, i, 4 + (i + 1) % 4, 4 + i) for i in range(4)]
    local = np.array(sides).reshape(-1)  # (24,): 8 triangles per box
    indices = (local[None, :] + 8 * np.arange(k)[:, None]).reshape(-1)
    shape = p.createCollisionShape(
        p.GEOM_MESH,
        vertices=vertices.reshape(-1, 3).tolist(),
        indices=indices.tolist(),
        physicsClientId=cid,
    )
    if shape < 0:
        raise RuntimeError("PyBullet could not build the obstacle mesh")
    body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape, physicsClientId=cid)
    p.setCollisionFilterGroupMask(body, -1, RAY_TARGET_GROUP, RAY_OWN_GROUP, physicsClientId=cid)
    return body


def add_solid_boxes(cid: int, obstacles: Sequence[Box], height_m: float) -> NDArray[np.int64]:
    """One static ``GEOM_BOX`` body per box, in :data:`SOLID_GROUP`, with zero collision
    margin (Bullet's default 4 cm rounds box corners); returns their ids."""
    solids = []
    for box in obstacles:
        shape = p.createCollisionShape(
            p.GEOM_BOX,
            halfExtents=[box.length / 2.0, box.width / 2.0, height_m / 2.0],
            physicsClientId=cid,
        )
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=shape,
            basePosition=[box.x, box.y, height_m / 2.0],
            baseOrientation=yaw_quaternion(box.yaw),
            physicsClientId=cid,
        )
        p.changeDynamics(body, -1, collisionMargin=0.0, physicsClientId=cid)
        p.setCollisionFilterGroupMask(body, -1, SOLID_GROUP, 0, physicsClientId=cid)
        solids.append(body)
    return np.array(solids, dtype=np.int64)


def add_robot_body(cid: int, radius_m: float, height_m: float) -> tuple[int, int]:
    """The robot's cylinder (zero margin, :data:`ROBOT_GROUP`), parked below the floor until
    the first reset; returns its collision shape and body ids."""
    shape = p.createCollisionShape(
        p.GEOM_CYLINDER, radius=radius_m, height=height_m, physicsClientId=cid
    )
    body = p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=shape,
        basePosition=[0.0, 0.0, PARKED_Z_M],
        physicsClientId=cid,
    )
    p.changeDynamics(body, -1, collisionMargin=0.0, physicsClientId=cid)
    p.setCollisionFilterGroupMask(body, -1, ROBOT_GROUP, 0, physicsClientId=cid)
    return shape, body


class RayCasts:
    """The lidar's rays cast on a client's ray-target mesh (``rayTestBatch``).

    Args:
        cid: The client holding the mesh (:func:`add_box_mesh`).
        angles_rad: ``(B,)`` beam angles in the sensor frame.
        max_range_m: Ray length (m); no hit within it is ``inf``.
        height_m: Height of the scan plane (m).
    """

    def __init__(
        self, cid: int, angles_rad: NDArray[np.float64], max_range_m: float, height_m: float
    ) -> None:
        self._angles = angles_rad
        self._max_range = max_range_m
        self._z = height_m
        # One scan's ray origins and ends (x and y rewritten every scan), made once.
        ends = np.zeros((len(angles_rad), 3))
        ends[:, 2] = height_m
        self._ends = (ends, ends.copy())
        self._args = {"collisionFilterMask": RAY_TARGET_GROUP, "physicsClientId": cid}
        self._live_args = {**self._args, "collisionFilterMask": RAY_TARGET_GROUP | ACTOR_GROUP}

    def cast_one(
        self, x: float, y: float, yaw: float, see_actors: bool = False
    ) -> NDArray[np.float64]:
        """``(B,)`` ranges (m) of one pose; the numbers of :meth:`cast` (each is the same
        float operation on the same values). ``see_actors``: the actors' bodies are hit too."""
        heading = yaw + self._angles
        origin, end = self._ends
        origin[:, 0] = x
        origin[:, 1] = y
        np.multiply(np.cos(heading), self._max_range, out=end[:, 0])
        end[:, 0] += x
        np.multiply(np.sin(heading), self._max_range, out=end[:, 1])
        end[:, 1] += y
        args = self._live_args if see_actors else self._args
        results = p.rayTestBatch(origin, end, numThreads=1, **args)
        return self._ranges_of(results, len(heading))

    def cast(self, q: NDArray[np.float64], num_threads: int) -> NDArray[np.float64]:
        """``(N, B)`` ranges (m) of ``(N, 3)`` poses, in batches of :data:`RAY_BATCH_SIZE`."""
        n_poses, n_beams = len(q), len(self._angles)
        n_rays = n_poses * n_beams
        ranges = np.full(n_rays, np.inf)
        for start in range(0, n_rays, RAY_BATCH_SIZE):
            k = np.arange(start, min(start + RAY_BATCH_SIZE, n_rays))
            pose = q[k // n_beams]
            heading = pose[:, 2] + self._angles[k % n_beams]
            origin = np.column_stack([pose[:, 0], pose[:, 1], np.full(len(k), self._z)])
            end = origin.copy()
            end[:, 0] += self._max_range * np.cos(heading)
            end[:, 1] += self._max_range * np.sin(heading)
            results = p.rayTestBatch(origin, end, numThreads=num_threads, **self._args)
            ranges[k] = self._ranges_of(results, len(k))
        return ranges.reshape(n_poses, n_beams)

    def _ranges_of(self, results: tuple, n_rays: int) -> NDArray[np.float64]:
        """Ranges (m) from ``rayTestBatch``'s records; ``inf`` where a ray hit nothing."""
        if len(results) != n_rays:
            raise RuntimeError(f"rayTestBatch returned {len(results)} results for {n_rays} rays")
        # Records (objectUniqueId, linkIndex, hitFraction, hitPosition, normal).
        max_range, inf = self._max_range, math.inf
        return np.array([r[2] * max_range if r[0] >= 0 else inf for r in results])


class ActorBodies:
    """The actors as PyBullet bodies the live scan hits: a cylinder per person, a box per
    forklift, moved to each step's :class:`~testbed.sim.records.ActorFrame`.

    PyBullet moves one body per call, so :meth:`move` loops over the actors: a few
    microseconds each, at the edge where the frame meets the engine.

    Args:
        cid: The ray targets' client.
        radii_m: ``(P,)`` people's radii.
        forklift_sizes_m: ``(F, 2)`` forklifts' lengths and widths.
        height_m: Height of every body (above the scan plane).
    """

    def __init__(
        self,
        cid: int,
        radii_m: NDArray[np.float64],
        forklift_sizes_m: NDArray[np.float64],
        height_m: float,
    ) -> None:
        self._cid = cid
        self._z = height_m / 2.0
        self._people = [
            self._add(cid, p.GEOM_CYLINDER, radius=float(r), height=height_m) for r in radii_m
        ]
        self._forklifts = [
            self._add(cid, p.GEOM_BOX, halfExtents=[float(a) / 2, float(b) / 2, height_m / 2])
            for a, b in forklift_sizes_m
        ]

    @staticmethod
    def _add(cid: int, geom: int, **shape: object) -> int:
        col = p.createCollisionShape(geom, physicsClientId=cid, **shape)
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=col,
            basePosition=[0.0, 0.0, PARKED_Z_M],
            physicsClientId=cid,
        )
        p.setCollisionFilterGroupMask(body, -1, ACTOR_GROUP, RAY_OWN_GROUP, physicsClientId=cid)
        return body

    def remove(self) -> None:
        """Take every body out of the client."""
        for body in self._people + self._forklifts:
            p.removeBody(body, physicsClientId=self._cid)

    def fits(self, n_people: int, n_forklifts: int) -> bool:
        """Whether these bodies are one per actor of a frame with these counts."""
        return len(self._people) == n_people and len(self._forklifts) == n_forklifts

    def move(self, people_xy: NDArray[np.float64], forklifts: NDArray[np.float64]) -> None:
        """Put the bodies at ``(P, 2)`` centres (NaN: parked) and ``(F, 5)`` footprints."""
        cid, z = self._cid, self._z
        for body, (x, y) in zip(self._people, people_xy.tolist(), strict=True):
            here = [x, y, z] if math.isfinite(x) else [0.0, 0.0, PARKED_Z_M]
            p.resetBasePositionAndOrientation(body, here, (0.0, 0.0, 0.0, 1.0), physicsClientId=cid)
        for body, (x, y, yaw, _, _) in zip(self._forklifts, forklifts.tolist(), strict=True):
            p.resetBasePositionAndOrientation(
                body, [x, y, z], yaw_quaternion(yaw), physicsClientId=cid
            )


@numba.njit(cache=True)
def near_boxes(xy, lo, hi):
    """``np.nonzero`` of the ``(M, K)`` mask of centres inside boxes' grown bounds, row by
    row: the simulator's collision broadphase, without the mask."""
    rows, cols = [], []
    for m in range(xy.shape[0]):
        x, y = xy[m, 0], xy[m, 1]
        for k in range(lo.shape[0]):
            if lo[k, 0] <= x <= hi[k, 0] and lo[k, 1] <= y <= hi[k, 1]:
                rows.append(m)
                cols.append(k)
    return rows, cols


def disconnect(cids: list[int]) -> None:
    """Release PyBullet clients (those still connected) and forget them."""
    for cid in cids:
        if p.isConnected(physicsClientId=cid):
            p.disconnect(physicsClientId=cid)
    cids.clear()
