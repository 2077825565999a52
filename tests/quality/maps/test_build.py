"""Log-odds mapping of laser scans and the pose corruptions of mapping defects: a square
room's walls where they are, order-free fusion, the jump and the drift where they belong,
one seed one result."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import square_room_log

from quality.maps.build import (
    POSE_DEFECTS,
    MapBuildConfig,
    PoseDefectConfig,
    build_grid,
    corrupt_poses,
    defect_mask,
    grid_frame,
)
from worlds.carmen import read_carmen
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.se2 import relative, wrap_angle

SIDE_M = 6.0
CONFIG = MapBuildConfig(resolution_m=0.1, margin_m=0.5)


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return read_carmen(square_room_log(tmp_path_factory.mktemp("log") / "room.log"))


def test_square_room_walls_are_occupied_and_its_inside_free(log):
    grid = build_grid(log.scans, config=CONFIG)
    xy = grid.cell_centers()[grid.occupied]
    # Every occupied cell is within a cell of a wall; the walls are seen all round.
    to_wall = np.minimum(np.abs(xy), np.abs(xy - SIDE_M)).min(axis=1)
    assert to_wall.max() <= CONFIG.resolution_m
    assert grid.occupied.sum() >= 0.9 * 4 * SIDE_M / CONFIG.resolution_m
    inside = np.all((xy := grid.cell_centers()) > 0.3, axis=-1) & np.all(xy < SIDE_M - 0.3, -1)
    assert grid.free[inside].mean() > 0.99
    outside = np.any(xy < -0.2, axis=-1) | np.any(xy > SIDE_M + 0.2, axis=-1)
    assert grid.unknown[outside].all()


def test_fusion_does_not_depend_on_scan_order(log):
    frame = grid_frame(log.scans, log.poses(), CONFIG)
    forward = build_grid(log.scans, config=CONFIG, frame=frame)
    backward = build_grid(log.scans[::-1], config=CONFIG, frame=frame)
    assert forward == backward


def test_registration_is_one_jump_that_later_poses_inherit(log):
    poses = log.poses()
    bad, what = corrupt_poses(poses, "registration", np.random.default_rng(3))
    k = what.first_scan
    assert what.last_scan == k and 0 < k < len(poses)
    np.testing.assert_array_equal(bad[:k], poses[:k])
    steps, bad_steps = relative(poses[:-1], poses[1:]), relative(bad[:-1], bad[1:])
    changed = np.flatnonzero(np.abs(steps - bad_steps).max(axis=1) > 1e-9)
    assert changed.tolist() == [k - 1]
    jump_m = np.hypot(*what.error[:2])
    lo, hi = PoseDefectConfig().jump_m
    assert lo <= jump_m <= hi


def test_loop_closure_drift_grows_over_its_segment_then_stays(log):
    poses = log.poses()
    bad, what = corrupt_poses(poses, "loop_closure", np.random.default_rng(1))
    a, b = what.first_scan, what.last_scan
    assert b > a
    np.testing.assert_array_equal(bad[:a], poses[:a])
    yaw_error = wrap_angle(bad[:, 2] - poses[:, 2])
    np.testing.assert_allclose(
        yaw_error[a : b + 1], np.arange(1, b - a + 2) / (b - a + 1) * what.error[2], atol=1e-9
    )
    np.testing.assert_allclose(yaw_error[b:], what.error[2], atol=1e-9)
    # After the segment the trajectory is rigid: the relative steps are the clean ones.
    np.testing.assert_allclose(
        relative(bad[b:-1], bad[b + 1 :]), relative(poses[b:-1], poses[b + 1 :]), atol=1e-9
    )


def test_same_seed_same_corruption_and_errors(log):
    poses = log.poses()
    for defect in POSE_DEFECTS:
        one, _ = corrupt_poses(poses, defect, np.random.default_rng(7))
        two, _ = corrupt_poses(poses, defect, np.random.default_rng(7))
        other, _ = corrupt_poses(poses, defect, np.random.default_rng(8))
        np.testing.assert_array_equal(one, two)
        assert not np.array_equal(one, other)
    with pytest.raises(InputError, match="unknown defect 'melt'"):
        corrupt_poses(poses, "melt", np.random.default_rng(0))
    with pytest.raises(InputError, match="needs 10"):
        corrupt_poses(poses[:5], "registration", np.random.default_rng(0))


def test_defect_mask_is_the_cells_the_corrupted_poses_changed(log):
    frame = grid_frame(log.scans, log.poses(), CONFIG)
    clean = build_grid(log.scans, config=CONFIG, frame=frame)
    bad, _ = corrupt_poses(log.poses(), "registration", np.random.default_rng(0))
    damaged = build_grid(log.scans, bad, CONFIG, frame)
    mask = defect_mask(clean, damaged)
    assert mask.any()
    np.testing.assert_array_equal(mask, clean.cells != damaged.cells)
    assert not defect_mask(clean, clean).any()
    with pytest.raises(InputError, match="different frames"):
        defect_mask(clean, OccupancyGrid(clean.cells, 0.2, clean.origin))


def test_build_refuses_missing_or_misshaped_poses(log):
    with pytest.raises(InputError, match="no scans"):
        build_grid([], config=CONFIG)
    with pytest.raises(InputError, match="finite poses"):
        build_grid(log.scans, np.zeros((3, 3)), CONFIG)
