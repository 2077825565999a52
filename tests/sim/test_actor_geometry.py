"""The compiled casts against discs and boxes agree with the numpy casts they replaced.

Both cast from the same poses. The compiled side takes cos and sin from libm, the numpy
side from its SIMD kernels (each within 1 ulp), and numpy projects with a matrix product
(which may fuse multiply-adds): ranges within 1e-11 relative (grazing rays, where the half
chord's square root amplifies its input's rounding, as tests/README.md allows), and the
same beams hit (away from grazing).
"""

import actor_reference as ref
import numpy as np
import pytest

from testbed.sim.actor_geometry import box_nearest, cast_shapes

pytestmark = pytest.mark.numerics

MAX_RANGE_M = 30.0


def _scene(seed):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.0, 20.0, (30, 2))
    centres[::9] = np.nan  # absent replayed people
    radii = rng.uniform(0.2, 0.5, 30)
    boxes = np.column_stack(
        [
            rng.uniform(0.0, 20.0, (5, 2)),
            rng.uniform(-np.pi, np.pi, 5),
            rng.uniform(0.5, 3.0, (5, 2)),
        ]
    )
    return centres, radii, boxes


def _reference(pose, angles, centres, radii, boxes):
    heading = pose[2] + angles
    dirs = np.column_stack([np.cos(heading), np.sin(heading)])
    origin = pose[:2]
    ok = np.isfinite(centres[:, 0])
    t = np.minimum(
        ref.cast_discs(origin, dirs, centres[ok], radii[ok]), ref.cast_boxes(origin, dirs, boxes)
    )
    return np.where(t <= MAX_RANGE_M, t, np.inf)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_ranges_are_the_numpy_ranges_within_rounding(seed):
    centres, radii, boxes = _scene(seed)
    angles = np.linspace(-np.pi, np.pi, 720, endpoint=False)
    rng = np.random.default_rng(100 + seed)
    for pose in np.column_stack([rng.uniform(0, 20, (10, 2)), rng.uniform(-np.pi, np.pi, 10)]):
        got = cast_shapes(pose, angles, centres, radii, boxes, MAX_RANGE_M)
        want = _reference(pose, angles, centres, radii, boxes)
        assert np.array_equal(np.isfinite(got), np.isfinite(want))
        hit = np.isfinite(want)
        assert hit.sum() > 100
        np.testing.assert_allclose(got[hit], want[hit], rtol=1e-11, atol=0.0)


def test_nearest_box_points_are_the_numpy_ones_within_rounding():
    centres, _, boxes = _scene(0)
    points = centres[np.isfinite(centres[:, 0])]
    dist, away = box_nearest(points, boxes)
    want_dist, want_away = ref.box_nearest(points, boxes)
    np.testing.assert_allclose(dist, want_dist, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(away, want_away, rtol=1e-12, atol=1e-12)


def test_a_ray_from_inside_a_shape_hits_it_at_zero_and_one_that_misses_gets_inf():
    centres = np.array([[0.0, 0.0], [10.0, 10.0]])
    radii = np.array([0.5, 0.5])
    boxes = np.array([[5.0, 0.0, 0.0, 2.0, 1.0]])
    angles = np.array([0.0, np.pi / 2, np.pi])
    inside = cast_shapes(np.zeros(3), angles, centres, radii, boxes, MAX_RANGE_M)
    assert np.array_equal(inside, [0.0, 0.0, 0.0])
    out = cast_shapes(np.array([0.0, 3.0, 0.0]), angles, centres, radii, boxes, MAX_RANGE_M)
    assert np.array_equal(out, [np.inf, np.inf, np.inf])
    # Straight at the box's near side (x = 4) and the disc's near edge.
    ahead = cast_shapes(
        np.array([1.0, 0.0, 0.0]), np.array([0.0, np.pi]), centres, radii, boxes, 30.0
    )
    assert ahead[0] == pytest.approx(3.0, abs=1e-12) and ahead[1] == pytest.approx(0.5, abs=1e-12)
