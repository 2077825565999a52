"""Grid ray casting: known answers, a brute-force reference, frames and edge cases."""

import numpy as np
import pytest

from worlds import OCCUPIED, Box, InputError, LidarSpec, OccupancyGrid, World
from worlds.raycast import raycast
from worlds.se2 import compose


def _room(resolution_m: float = 0.05) -> OccupancyGrid:
    walls = (
        Box(5.0, 0.1, 0.0, 10.0, 0.2, "wall"),
        Box(5.0, 7.9, 0.0, 10.0, 0.2, "wall"),
        Box(0.1, 4.0, 0.0, 0.2, 8.0, "wall"),
        Box(9.9, 4.0, 0.0, 0.2, 8.0, "wall"),
    )
    return OccupancyGrid.from_world(World("room", (0.0, 0.0, 10.0, 8.0), walls), resolution_m)


def _march(grid: OccupancyGrid, poses: np.ndarray, angles: np.ndarray, max_range: float):
    """Reference: sample every ray densely and report the first occupied sample."""
    step = grid.resolution_m / 200.0
    t = np.arange(0.0, max_range, step)
    a = poses[:, 2:3] + angles[None, :]
    ranges = np.full(a.shape, np.inf)
    for chunk in np.array_split(np.arange(len(t)), 40):
        tt = t[chunk]
        x = poses[:, 0, None, None] + np.cos(a)[..., None] * tt
        y = poses[:, 1, None, None] + np.sin(a)[..., None] * tt
        hit = grid.values_at(np.stack([x, y], axis=-1)) == OCCUPIED
        first = np.where(hit.any(axis=-1), tt[np.argmax(hit, axis=-1)], np.inf)
        ranges = np.where(np.isinf(ranges), first, ranges)
    return ranges, step


def test_axis_aligned_known_answers():
    grid = _room()
    spec = LidarSpec(beams=4, max_range_m=20.0)
    ranges = raycast(grid, [2.0, 3.0, 0.0], spec)
    # Beams at -pi, -pi/2, 0, pi/2: to the inner faces of the walls at x=0.2, y=0.2, x=9.8, y=7.8.
    np.testing.assert_allclose(ranges, [1.8, 2.8, 7.8, 4.8], atol=1e-9)


def test_matches_dense_reference_on_random_boxes():
    rng = np.random.default_rng(1)
    boxes = tuple(
        Box(*rng.uniform(2, 18, 2), rng.uniform(-3, 3), *rng.uniform(0.1, 3.0, 2))
        for _ in range(30)
    )
    grid = OccupancyGrid.from_world(World("clutter", (0.0, 0.0, 20.0, 20.0), boxes), 0.1)
    poses = np.c_[rng.uniform(0, 20, (60, 2)), rng.uniform(-3, 3, 60)]
    poses = poses[grid.values_at(poses[:, :2]) != OCCUPIED]
    spec = LidarSpec(beams=45, max_range_m=15.0)
    got = raycast(grid, poses, spec)
    want, step = _march(grid, poses, spec.angles(), spec.max_range_m)
    hit = np.isfinite(got)
    assert hit.mean() > 0.3
    # Every reported hit lies on an occupied cell...
    a = poses[:, 2:3] + spec.angles()[None, :]
    ends = poses[:, None, :2] + (got + 1e-7)[..., None] * np.stack([np.cos(a), np.sin(a)], -1)
    assert np.all(grid.values_at(ends[hit]) == OCCUPIED)
    # ...and the dense reference never finds an occupied sample before it.
    assert np.all(want >= got - 1e-9)
    # The reference can step over a corner the ray clips for less than one step; rarely.
    assert np.mean(np.abs(got[hit] - want[hit]) <= step + 1e-9) > 0.99
    assert np.array_equal(np.isinf(got), np.isinf(want))


def test_rotated_and_shifted_origin_gives_same_ranges():
    grid = _room(0.1)
    origin = np.array([3.0, -2.0, 0.7])
    moved = OccupancyGrid(grid.cells, grid.resolution_m, origin)
    poses = np.array([[2.0, 3.0, 0.3], [5.0, 5.0, -2.0], [8.0, 1.5, 3.0]])
    spec = LidarSpec(beams=72, max_range_m=20.0)
    np.testing.assert_allclose(
        raycast(moved, compose(origin, poses), spec), raycast(grid, poses, spec), atol=1e-9
    )


def test_no_return_beyond_max_range_or_outside_grid():
    empty = OccupancyGrid(np.zeros((50, 50), np.int8), 0.1)
    assert np.isinf(raycast(empty, [2.5, 2.5, 0.0], LidarSpec(beams=16))).all()
    short = raycast(_room(), [2.0, 3.0, 0.0], LidarSpec(beams=4, max_range_m=2.0))
    assert np.isfinite(short).tolist() == [True, False, False, False]


def test_sensor_inside_obstacle_reads_zero_and_shapes():
    grid = _room()
    spec = LidarSpec(beams=10)
    assert np.all(raycast(grid, [0.1, 4.0, 0.0], spec) == 0.0)
    assert raycast(grid, np.zeros((0, 3)) + 1.0, spec).shape == (0, 10)
    assert raycast(grid, np.full((7, 3), 1.0), spec).shape == (7, 10)
    assert raycast(grid, [1.0, 1.0, 0.0], spec, angles_rad=[0.0, 1.0]).shape == (2,)


def test_nan_pose_is_a_clear_error():
    with pytest.raises(InputError, match="poses"):
        raycast(_room(), [1.0, np.nan, 0.0], LidarSpec())


def test_rays_from_cell_boundaries_along_the_axes_finish_exactly():
    # A pose on a cell corner (0.25 m cells: exact in binary) near the walls, with beams at
    # -pi and 3 pi / 2, whose sine or cosine is -1e-16 instead of 0: the march must not
    # crawl along the boundary (it took seconds per ray) and must find the inner faces of
    # the walls at x = 0.25 and y = 0.25.
    grid = _room(0.25)
    pose = np.array([[0.5, 0.5, 0.0]])
    angles = np.array([-np.pi, 1.5 * np.pi, np.pi, -0.5 * np.pi])
    got = raycast(grid, pose, LidarSpec(max_range_m=30.0), angles)
    np.testing.assert_allclose(got[0], [0.25, 0.25, 0.25, 0.25], atol=1e-9)


# Ranges from two paths that take the rays' directions from different cos and sin (libm's
# and numpy's, SIMD kernels on AVX-512: 1-2 ulps apart) or from arrays of other lengths
# and strides (which numpy may send down other loops). A grazing ray amplifies a
# direction's rounding: moving every yaw here by 2 ulps moves the ranges by at most
# 1.3e-13 relative; 1e-11 leaves two decades. Zero ranges (inside a wall) need the
# absolute 1e-12 m; no-returns (inf) must match exactly.
RANGE_RTOL, RANGE_ATOL_M = 1e-11, 1e-12


@pytest.mark.numerics
def test_batches_and_single_scans_give_the_same_ranges():
    # Large batches run in parallel over poses, single scans on the calling thread; both
    # march four beams side by side, so beam counts that are not a multiple of four too.
    # A batch is cast block by block of the map, whatever its order: reversed poses give
    # the reversed ranges (to rounding: see RANGE_RTOL).
    grid = _room(0.1)
    rng = np.random.default_rng(5)
    poses = np.c_[rng.uniform(0.5, 9.5, (200, 2)), rng.uniform(-3, 3, 200)]
    for beams in (1, 3, 45):
        spec = LidarSpec(beams=beams, max_range_m=20.0)
        batch = raycast(grid, poses, spec)
        singles = np.stack([raycast(grid, pose, spec) for pose in poses[:20]])
        close = {"rtol": RANGE_RTOL, "atol": RANGE_ATOL_M}
        np.testing.assert_allclose(batch[:20], singles, **close)
        np.testing.assert_allclose(raycast(grid, poses[::-1], spec), batch[::-1], **close)


@pytest.mark.numerics
def test_cast_one_gives_the_batch_ranges_within_rounding():
    # A simulator's scan takes the one-pose path (floats in, no batch set-up, libm's cos
    # and sin), yaws out of range included: the batch's ranges within RANGE_RTOL.
    from worlds.raycast import RayCaster

    grid = _room(0.1)
    rng = np.random.default_rng(8)
    poses = np.c_[rng.uniform(0.5, 9.5, (60, 2)), rng.uniform(-9, 9, 60)]
    caster = RayCaster(grid, LidarSpec(beams=45, max_range_m=20.0))
    batch = caster.cast(poses)
    singles = np.stack([caster.cast_one(*pose.tolist()) for pose in poses])
    np.testing.assert_allclose(singles, batch, rtol=RANGE_RTOL, atol=RANGE_ATOL_M)
