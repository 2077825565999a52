"""Defect injection, per-cell scores, local baselines and Filatov's global metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import box_world
from scipy import ndimage

from quality.maps.defects import (
    DEFECTS,
    DefectConfig,
    evaluation_domain,
    filatov_metrics,
    harris_corners,
    inject_defect,
    local_corner_density,
    local_occupied_proportion,
    percentile_threshold,
    pick_regions,
    score_cells,
    window_sums,
)
from worlds.errors import InputError
from worlds.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid


@pytest.fixture(scope="module")
def clean() -> OccupancyGrid:
    """The 10 x 8 m box world at 0.05 m: 200 x 160 cells, walls and four obstacles."""
    return OccupancyGrid.from_world(box_world(), 0.05)


def _room(h: int = 40, w: int = 50, gap: bool = False) -> OccupancyGrid:
    """An unknown field with one walled room (1-cell walls) of free cells in the middle."""
    cells = np.full((h, w), UNKNOWN, np.int8)
    cells[5:35, 5:45] = OCCUPIED
    cells[6:34, 6:44] = FREE
    if gap:
        cells[20:23, 5] = FREE
    return OccupancyGrid(cells, 0.05)


def _within_regions(mask: np.ndarray, regions: np.ndarray, margin: int = 0) -> bool:
    allowed = np.zeros(mask.shape, bool)
    for r0, c0, r1, c1 in regions:
        allowed[max(r0 - margin, 0) : r1 + margin, max(c0 - margin, 0) : c1 + margin] = True
    return not (mask & ~allowed).any()


@pytest.mark.parametrize("defect", DEFECTS)
def test_mask_is_exactly_the_changed_cells_inside_the_regions(clean, defect):
    before = clean.cells.copy()
    d = inject_defect(clean, defect, np.random.default_rng(3))
    np.testing.assert_array_equal(clean.cells, before)  # the input is not modified
    np.testing.assert_array_equal(d.mask, d.grid.cells != clean.cells)
    assert d.mask.any()
    assert 1 <= len(d.regions) <= DefectConfig().regions
    margin = DefectConfig().gap_cells // 2 if defect == "missing_walls" else 0
    assert _within_regions(d.mask, d.regions, margin)


@pytest.mark.parametrize("defect", DEFECTS)
def test_same_seed_same_defect_other_seed_other_defect(clean, defect):
    config = DefectConfig(regions=2)  # fewer than the eligible places, so the seed picks
    a = inject_defect(clean, defect, np.random.default_rng(5), config)
    b = inject_defect(clean, defect, np.random.default_rng(5), config)
    np.testing.assert_array_equal(a.grid.cells, b.grid.cells)
    others = (inject_defect(clean, defect, np.random.default_rng(s), config) for s in range(6, 10))
    assert any(not np.array_equal(a.grid.cells, c.grid.cells) for c in others)


def test_each_defect_changes_cells_the_way_it_says(clean):
    rng = np.random.default_rng(0)
    config = DefectConfig()
    for defect, (old, new) in {
        "doubled_walls": ((FREE, UNKNOWN), OCCUPIED),
        "thickened_walls": ((FREE, UNKNOWN), OCCUPIED),
        "missing_walls": ((OCCUPIED,), FREE),
        "speckle": ((FREE,), OCCUPIED),
    }.items():
        d = inject_defect(clean, defect, rng, config)
        assert np.isin(clean.cells[d.mask], old).all(), defect
        assert (d.grid.cells[d.mask] == new).all(), defect
    blob = inject_defect(clean, "unexplored", rng, config)
    assert (clean.cells[blob.mask] != UNKNOWN).all()
    assert (blob.grid.cells[blob.mask] == UNKNOWN).all()


def test_thickened_cells_lie_within_the_dilation_radius_of_a_wall(clean):
    config = DefectConfig(thicken_cells=3)
    d = inject_defect(clean, "thickened_walls", np.random.default_rng(1), config)
    dist = ndimage.distance_transform_edt(~clean.occupied)
    assert dist[d.mask].max() <= 3.0
    assert dist[d.mask].max() > 2.0  # it does grow by the full radius somewhere


def test_doubled_walls_copy_walls_at_the_requested_offset(clean):
    config = DefectConfig(shift_cells=(6.0, 6.0), rotation_deg=0.0)
    d = inject_defect(clean, "doubled_walls", np.random.default_rng(2), config)
    dist = ndimage.distance_transform_edt(~clean.occupied)
    # A copy shifted by 6 cells lands at most 6 (plus rounding) cells from a wall.
    assert dist[d.mask].max() <= 6.0 + math.sqrt(2)
    assert np.median(dist[d.mask]) >= 2.0  # mostly clear of the original wall


def test_speckle_density_is_close_to_the_configured_probability(clean):
    config = DefectConfig(speckle_density=0.05)
    d = inject_defect(clean, "speckle", np.random.default_rng(4), config)
    region = np.zeros(clean.shape, bool)
    for r0, c0, r1, c1 in d.regions:
        region[r0:r1, c0:c1] = True
    n_free = np.count_nonzero(region & clean.free)
    rate = d.mask.sum() / n_free
    assert abs(rate - 0.05) < 4.0 * math.sqrt(0.05 * 0.95 / n_free)


def test_regions_do_not_overlap_and_hold_walls(clean):
    config = DefectConfig(regions=3, region_cells=40)
    regions = pick_regions(clean, config, np.random.default_rng(0))
    cover = np.zeros(clean.shape, int)
    for r0, c0, r1, c1 in regions:
        cover[r0:r1, c0:c1] += 1
        assert clean.occupied[r0:r1, c0:c1].mean() >= config.min_occupied
    assert cover.max() == 1


def test_bad_inputs_fail_with_clear_errors(clean):
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="unknown defect"):
        inject_defect(clean, "coffee_stain", rng)
    empty = OccupancyGrid(np.zeros((100, 100), np.int8), 0.05)
    with pytest.raises(InputError, match="occupied"):
        inject_defect(empty, "doubled_walls", rng)
    small = OccupancyGrid(np.zeros((20, 20), np.int8), 0.05)
    with pytest.raises(InputError, match="smaller than one defect region"):
        inject_defect(small, "speckle", rng)
    with pytest.raises(InputError, match="speckle_density"):
        DefectConfig(speckle_density=0.0)


def test_window_sums_match_direct_sums():
    rng = np.random.default_rng(0)
    mask = rng.random((30, 40)) < 0.3
    rows, cols = rng.integers(0, 23, 50), rng.integers(0, 33, 50)
    direct = [mask[r : r + 7, c : c + 7].sum() for r, c in zip(rows, cols, strict=True)]
    np.testing.assert_array_equal(window_sums(mask, rows, cols, 7), direct)


def test_scores_of_perfect_inverted_and_random_detectors():
    rng = np.random.default_rng(0)
    mask = np.zeros((100, 100), bool)
    mask[40:50, 40:60] = True
    domain = np.ones_like(mask)
    perfect = score_cells(mask.astype(float), mask, domain, flags=mask)
    assert perfect.auroc == 1.0 and perfect.average_precision == 1.0 and perfect.iou == 1.0
    assert score_cells(-mask.astype(float), mask, domain).auroc == 0.0
    noise = score_cells(rng.random(mask.shape), mask, domain, flags=np.zeros_like(mask))
    assert abs(noise.auroc - 0.5) < 0.05
    assert noise.average_precision < 0.1  # about the positive rate, 0.02
    assert noise.iou == 0.0
    assert math.isnan(score_cells(rng.random(mask.shape), mask, domain).iou)


def test_scores_ignore_cells_outside_the_domain():
    mask = np.zeros((20, 20), bool)
    mask[5, 5] = True
    score = np.zeros((20, 20))
    score[5, 5] = 1.0
    score[15, 15] = 2.0  # a false alarm outside the domain
    domain = np.ones_like(mask)
    domain[15, 15] = False
    assert score_cells(score, mask, domain).auroc == 1.0
    assert score_cells(score, mask, np.ones_like(mask)).auroc < 1.0
    assert math.isnan(score_cells(score, np.zeros_like(mask), domain).auroc)


def test_evaluation_domain_is_known_in_either_map():
    room = _room()
    blob = inject_defect(
        room, "unexplored", np.random.default_rng(0), DefectConfig(region_cells=30, regions=1)
    )
    domain = evaluation_domain(room, blob.grid)
    np.testing.assert_array_equal(domain, ~room.unknown)
    assert domain[blob.mask].all()


def test_percentile_threshold_leaves_the_requested_share_above():
    rng = np.random.default_rng(0)
    score = rng.random((200, 200))
    domain = np.ones(score.shape, bool)
    tau = percentile_threshold(score, domain, 99.0)
    assert abs((score > tau).mean() - 0.01) < 0.002
    with pytest.raises(InputError, match="percentile"):
        percentile_threshold(score, domain, 120.0)
    with pytest.raises(InputError, match="no known cell"):
        percentile_threshold(score, np.zeros_like(domain), 99.0)


def test_local_occupied_proportion_known_answer():
    cells = np.zeros((9, 9), np.int8)
    cells[4, 4] = OCCUPIED
    p = local_occupied_proportion(OccupancyGrid(cells, 0.05), 3)
    assert p[4, 4] == pytest.approx(1 / 9)
    assert p[3:6, 3:6] == pytest.approx(np.full((3, 3), 1 / 9))
    assert p.sum() == pytest.approx(1.0)


def test_harris_finds_the_four_corners_of_a_block_and_none_on_straight_walls():
    cells = np.zeros((60, 60), np.int8)
    cells[20:40, 15:45] = OCCUPIED
    corners = np.argwhere(harris_corners(OccupancyGrid(cells, 0.05)))
    truth = np.array([[20, 15], [20, 44], [39, 15], [39, 44]])
    dist = np.linalg.norm(corners[:, None, :] - truth[None, :, :], axis=-1)
    assert len(corners) == 4
    assert dist.min(axis=1).max() <= 2.0  # every corner found is at a true corner
    assert dist.min(axis=0).max() <= 2.0  # every true corner is found
    wall = np.zeros((60, 60), np.int8)
    wall[30, :] = OCCUPIED  # a wall through the whole map: no corner
    assert not harris_corners(OccupancyGrid(wall, 0.05)).any()
    assert not harris_corners(OccupancyGrid(np.zeros((10, 10), np.int8), 0.05)).any()
    density = local_corner_density(OccupancyGrid(cells, 0.05), 10)
    assert density.sum() == pytest.approx(4.0)


def test_filatov_metrics_known_answers():
    closed, opened = filatov_metrics(_room()), filatov_metrics(_room(gap=True))
    assert closed.enclosed_areas == 1
    assert opened.enclosed_areas == 0
    walls = 2 * 40 + 2 * 28
    assert closed.occupied_proportion == pytest.approx(walls / (30 * 40))
    assert closed.corner_count >= 4
    two = _room().cells.copy()
    two[6:34, 25] = OCCUPIED  # a partition wall: two rooms
    assert filatov_metrics(OccupancyGrid(two, 0.05)).enclosed_areas == 2


def test_doubled_walls_raise_the_global_metrics(clean):
    d = inject_defect(clean, "doubled_walls", np.random.default_rng(0))
    before, after = filatov_metrics(clean), filatov_metrics(d.grid)
    assert after.occupied_proportion > before.occupied_proportion
    assert after.corner_count >= before.corner_count


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"shift_cells": (10.0, 5.0)}, "shift_cells"), ({"blob_radius_cells": (0.0, 4.0)},
     "blob_radius_cells"), ({"regions": 0}, "regions"), ({"max_unknown": 1.5}, "max_unknown")],
)  # fmt: skip
def test_bad_defect_config_names_the_field(kwargs, name):
    with pytest.raises(InputError, match=rf"defects\.{name}"):
        DefectConfig(**kwargs)
