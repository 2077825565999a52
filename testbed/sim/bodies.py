"""The PyBullet bodies of a world: one ray-target mesh and the rays cast on it
(:class:`RayCasts`), the collision groups, and the collision broadphase.

Rays see only the mesh (:func:`add_box_mesh`); the solid boxes and the robot sit in
collision groups no ray mask names (see :mod:`testbed.sim.simulator`).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pybullet as p
from numpy.typing import NDArray

# Collision groups. Rays are cast with a mask that sees only the ray-target mesh; the
# solids and the robot are in groups no ray mask names. A ray's own group is Bullet's
# DefaultFilter (1), so the mesh's mask must contain it for rays to hit the mesh.
RAY_TARGET_GROUP = 0b001
SOLID_GROUP = 0b010
ROBOT_GROUP = 0b100
RAY_OWN_GROUP = 0b001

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

    def cast_one(self, x: float, y: float, yaw: float) -> NDArray[np.float64]:
        """``(B,)`` ranges (m) of one pose; the numbers of :meth:`cast` (each is the same
        float operation on the same values)."""
        heading = yaw + self._angles
        origin, end = self._ends
        origin[:, 0] = x
        origin[:, 1] = y
        np.multiply(np.cos(heading), self._max_range, out=end[:, 0])
        end[:, 0] += x
        np.multiply(np.sin(heading), self._max_range, out=end[:, 1])
        end[:, 1] += y
        results = p.rayTestBatch(origin, end, numThreads=1, **self._args)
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
