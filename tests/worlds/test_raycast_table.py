"""The lookup-table ray caster: known answers, error against the exact caster, the cache."""

import numpy as np
import pytest
from helpers import box_world, random_free_poses

from worlds import FREE, OCCUPIED, InputError, LidarSpec, OccupancyGrid
from worlds.raycast import raycast
from worlds.raycast_table import NO_HIT, build_range_table, load_or_build, table_key
from worlds.se2 import compose

BINS = 360


@pytest.fixture(scope="module")
def grid():
    return OccupancyGrid.from_world(box_world(), 0.05)


@pytest.fixture(scope="module")
def table(grid):
    return build_range_table(grid, BINS)


def test_beams_on_bin_directions_from_cell_centres_are_exact(grid, table):
    # A cell centre on the clear line y = 4 (see box_world), beams on the bin directions.
    pose = np.array([5.025, 4.025, 0.0])
    spec = LidarSpec(beams=BINS, max_range_m=30.0)
    got, want = table.cast(pose, spec), raycast(grid, pose, spec)
    axis = [0, 90, 180, 270]  # -pi, -pi/2, 0, pi/2: straight along the cells
    np.testing.assert_allclose(got[axis], want[axis], atol=0.05 / 16)


def test_error_against_the_exact_caster_is_bounded(grid, table):
    poses = random_free_poses(grid, 300, np.random.default_rng(0))
    spec = LidarSpec(beams=180, max_range_m=12.0)
    exact, approx = raycast(grid, poses, spec), table.cast(poses, spec)
    assert np.mean(np.isfinite(exact) == np.isfinite(approx)) > 0.99
    both = np.isfinite(exact) & np.isfinite(approx)
    diff = np.abs(exact[both] - approx[both])
    # Half a degree of quantisation at up to 12 m, and half a cell across the ray.
    assert np.median(diff) <= 0.03
    assert np.percentile(diff, 95) <= 0.15


def test_grid_frame_and_edge_cases(grid, table):
    spec = LidarSpec(beams=8, max_range_m=3.0)
    moved_origin = np.array([2.0, -1.0, 0.6])
    moved = OccupancyGrid(grid.cells, grid.resolution_m, moved_origin)
    poses = np.array([[5.0, 4.0, 0.3], [1.0, 1.0, -2.0]])
    np.testing.assert_allclose(
        build_range_table(moved, BINS).cast(compose(moved_origin, poses), spec),
        table.cast(poses, spec),
        atol=1e-9,
    )
    inside = np.argwhere(grid.cells == OCCUPIED)[0][::-1]
    occupied_pose = np.r_[grid.cell_to_world(inside), 0.0]
    np.testing.assert_array_equal(table.cast(occupied_pose, spec), 0.0)
    np.testing.assert_array_equal(table.cast([-1.0, 4.0, 0.0], spec), np.inf)
    # Beyond max range: no return.
    assert np.isinf(table.cast([5.0, 4.0, 0.0], spec)).any()
    assert table.nbytes == grid.cells.size * BINS * 2
    assert table.ranges.max() <= NO_HIT
    with pytest.raises(InputError, match="bin"):
        build_range_table(grid, 0)


def test_cached_table_is_reused_and_a_changed_grid_gets_its_own(tmp_path):
    small = OccupancyGrid.from_world(box_world(), 0.2)
    first = load_or_build(small, 36, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.npy"))) == 1
    again = load_or_build(small, 36, cache_dir=tmp_path)
    np.testing.assert_array_equal(first.ranges, again.ranges)
    assert isinstance(again.ranges, np.memmap)
    cells = small.cells.copy()
    cells[tuple(np.argwhere(cells == FREE)[0])] = OCCUPIED
    changed = OccupancyGrid(cells, small.resolution_m, small.origin)
    assert table_key(changed, 36) != table_key(small, 36)
    load_or_build(changed, 36, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.npy"))) == 2


def test_bin_wrap_is_pythons_modulo():
    from worlds.raycast_table import _wrap_bin

    for bins in (1, 7, 360):
        for k in range(-5 * bins, 5 * bins):
            assert _wrap_bin(k, bins) == k % bins


def test_cast_one_is_cast_of_one_pose(grid, table):
    spec = LidarSpec(beams=60, max_range_m=6.0)
    moved = OccupancyGrid(grid.cells, grid.resolution_m, np.array([2.0, -1.0, 0.6]))
    moved_table = build_range_table(moved, BINS)
    rng = np.random.default_rng(4)
    for t in (table, moved_table):
        for x, y, yaw in rng.uniform([0.0, 0.0, -4.0], [10.0, 8.0, 4.0], (50, 3)):
            np.testing.assert_array_equal(
                t.cast_one(x, y, yaw, spec.angles(), spec.max_range_m),
                t.cast([x, y, yaw], spec),
            )
