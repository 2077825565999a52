"""Distances between points, segments and oriented boxes: known answers and sampling."""

from __future__ import annotations

import numpy as np

from worlds.distances import box_distance, segment_box_distance, segment_distance


def test_box_distance_known_answers() -> None:
    box = [0.0, 0.0, 0.0, 2.0, 1.0]  # x in [-1, 1], y in [-0.5, 0.5]
    pts = [[3.0, 0.0], [0.0, 1.5], [4.0, 4.5], [0.2, 0.1], [1.0, 0.5]]
    np.testing.assert_allclose(box_distance([box], pts)[0], [2.0, 1.0, 5.0, 0.0, 0.0])
    # Rotated a quarter turn, the 2 m length runs along y.
    rotated = [1.0, 1.0, np.pi / 2, 2.0, 1.0]
    np.testing.assert_allclose(box_distance([rotated], [[1.0, 3.0], [2.5, 1.0]])[0], [1.0, 1.0])


def test_segment_distance_known_answers() -> None:
    seg = [[[0.0, 0.0], [2.0, 0.0]]]
    pts = [[1.0, 1.0], [-3.0, 4.0], [2.0, -0.5], [1.5, 0.0]]
    np.testing.assert_allclose(segment_distance(seg, pts)[0], [1.0, 5.0, 0.5, 0.0])
    # A degenerate segment is a point.
    np.testing.assert_allclose(segment_distance([[[1.0, 1.0], [1.0, 1.0]]], [[4.0, 5.0]]), [[5.0]])


def test_segment_box_distance_known_answers() -> None:
    box = [[0.0, 0.0, 0.0, 2.0, 2.0]]  # the square [-1, 1]^2
    segs = [
        [[-3.0, 0.0], [3.0, 0.0]],  # through the middle: no end point inside
        [[-3.0, 2.0], [3.0, 2.0]],  # parallel, 1 m above
        [[2.0, 3.0], [3.0, 2.0]],  # off the corner (1, 1): closest at (2.5, 2.5)
        [[0.5, 0.5], [0.6, 0.6]],  # inside
        [[-3.0, 1.5], [1.5, -3.0]],  # cuts the corner at (-1, -1)
        [[1.0, -3.0], [1.0, 3.0]],  # along an edge
    ]
    expected = [0.0, 1.0, np.hypot(1.5, 1.5), 0.0, 0.0, 0.0]
    np.testing.assert_allclose(segment_box_distance(segs, box)[:, 0], expected)


def test_segment_box_distance_matches_dense_sampling() -> None:
    rng = np.random.default_rng(7)
    boxes = np.column_stack(
        [rng.uniform(-3, 3, (20, 2)), rng.uniform(-np.pi, np.pi, 20), rng.uniform(0.2, 2, (20, 2))]
    )
    segs = rng.uniform(-5, 5, (30, 2, 2))
    exact = segment_box_distance(segs, boxes)
    t = np.linspace(0.0, 1.0, 4001)[:, None]
    for s, seg in enumerate(segs):
        pts = (1 - t) * seg[0] + t * seg[1]
        sampled = box_distance(boxes, pts).min(axis=1)
        step = np.linalg.norm(seg[1] - seg[0]) / 4000
        # Sampling can only overestimate, by at most half a step.
        assert np.all(exact[s] <= sampled + 1e-12)
        assert np.all(sampled - exact[s] <= step / 2 + 1e-9)
