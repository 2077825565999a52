"""The lidar's mount from a tf tree: chains, either direction, ROS 1's leading slashes."""

from __future__ import annotations

import math

import numpy as np

from testbed.io.bag_messages import Messages
from testbed.io.frames import frame_pose, tf_edges
from worlds.se2 import compose, inverse

PLATE = np.array([0.1, 0.05, 0.0])
LASER = np.array([0.1, 0.0, math.pi / 2])


def _tf(parent, child, pose):
    return Messages().T["tf2_msgs/msg/TFMessage"](
        transforms=[Messages().transform(pose, 0, parent, child)]
    )


def test_a_chain_through_a_plate_with_ros1_slashes():
    msgs = [_tf("/base_link", "/plate", PLATE), _tf("plate", "laser", LASER)]
    edges = tf_edges(msgs)
    assert set(edges) == {("base_link", "plate"), ("plate", "laser")}
    want = compose(PLATE, LASER).reshape(3)
    np.testing.assert_allclose(frame_pose(edges, "base_link", "/laser"), want, atol=1e-12)
    # The other way round: the base in the laser's frame.
    np.testing.assert_allclose(
        frame_pose(edges, "laser", "base_link"), inverse(want).reshape(3), atol=1e-12
    )
    np.testing.assert_array_equal(frame_pose(edges, "base_link", "base_link"), np.zeros(3))
    assert frame_pose(edges, "base_footprint", "laser") is None


def test_the_first_transform_of_a_pair_is_kept():
    edges = tf_edges([_tf("base_link", "laser", LASER), _tf("base_link", "laser", PLATE)])
    np.testing.assert_allclose(edges[("base_link", "laser")], LASER, atol=1e-12)
