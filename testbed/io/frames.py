"""A bag's tf tree, planar: the lidar's pose on the robot from ``/tf_static`` and ``/tf``.

A scan is in its ``header.frame_id``; the localisers want its end points in the robot's
base frame (``base_link`` or ``base_footprint``). The transform between the two is a chain
of tf edges, each ``parent -> child`` with the child's pose in the parent's frame (for
example base_link -> plate -> laser), usually latched once on ``/tf_static``, sometimes
repeated on ``/tf``. :func:`frame_pose` finds that chain in either direction and composes
it. Only the planar part (x, y, yaw) is kept: the lidar scans a plane parallel to the
floor. ROS 1 frame ids may start with ``/``; they are read without it.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from testbed.io.bag_messages import transform_from_msg
from worlds.se2 import compose, inverse


def frame_id(name: str) -> str:
    """A tf frame id without ROS 1's leading ``/``."""
    return name.lstrip("/")


def tf_edges(messages: Iterable[Any]) -> dict[tuple[str, str], NDArray[np.float64]]:
    """``{(parent, child): (3,) pose of child in parent}`` of ``tf2_msgs/TFMessage``s; the
    first transform of each pair is kept (mounts do not move)."""
    edges: dict[tuple[str, str], NDArray[np.float64]] = {}
    for msg in messages:
        for t in msg.transforms:
            key = (frame_id(t.header.frame_id), frame_id(t.child_frame_id))
            edges.setdefault(key, transform_from_msg(t.transform))
    return edges


def frame_pose(
    edges: dict[tuple[str, str], NDArray[np.float64]], base: str, frame: str
) -> NDArray[np.float64] | None:
    """``(3,)`` pose of ``frame`` in ``base`` through the tf edges (either direction), or
    ``None`` when they do not connect the two; the identity for ``frame == base``."""
    base, frame = frame_id(base), frame_id(frame)
    links: dict[str, list[tuple[str, NDArray[np.float64]]]] = {}
    for (parent, child), pose in edges.items():
        links.setdefault(parent, []).append((child, pose))
        links.setdefault(child, []).append((parent, inverse(pose).reshape(3)))
    found = {base: np.zeros(3)}
    queue = deque([base])
    while queue:
        name = queue.popleft()
        for other, pose in links.get(name, []):
            if other not in found:
                found[other] = compose(found[name], pose).reshape(3)
                queue.append(other)
    return found.get(frame)
