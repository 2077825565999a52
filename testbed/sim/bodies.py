"""The PyBullet bodies of a world: one ray-target mesh, and the collision groups.

Rays see only the mesh (:func:`add_box_mesh`); the solid boxes and the robot sit in
collision groups no ray mask names (see :mod:`testbed.sim.simulator`).
"""

from __future__ import annotations

import math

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
