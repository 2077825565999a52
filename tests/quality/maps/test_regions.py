"""Flagged cells grouped into ranked regions, and region precision / recall: known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quality.maps.regions import (
    RegionConfig,
    flag_regions,
    group_cells,
    precision_at_recall,
    ranked_precision_recall,
    region_scores,
)

CONFIG = RegionConfig(merge_cells=1, min_cells=2)


def blocks() -> tuple[np.ndarray, np.ndarray]:
    """A 20 x 30 score map with three flagged blocks of different strength and one lone cell."""
    score = np.zeros((20, 30))
    score[2:5, 2:5] = 1.0  # 9 cells, mass 9 * (1 - 0.5)
    score[10:12, 10:20] = 2.0  # 20 cells, mass 20 * 1.5: the top region
    score[15:17, 25:27] = 0.75  # 4 cells, mass 1
    score[0, 29] = 5.0  # a lone cell: dropped by min_cells
    return score, score > 0.5


def test_regions_are_ranked_by_mass_with_area_box_and_peak():
    score, flags = blocks()
    regions, ranks = flag_regions(score, flags, 0.5, CONFIG)
    assert [r.rank for r in regions] == [1, 2, 3]
    assert [r.area_cells for r in regions] == [20, 9, 4]
    assert [r.box for r in regions] == [(10, 10, 12, 20), (2, 2, 5, 5), (15, 25, 17, 27)]
    assert [r.mass for r in regions] == pytest.approx([30.0, 4.5, 1.0])
    assert [r.peak for r in regions] == [2.0, 1.0, 0.75]
    assert ranks[11, 15] == 1 and ranks[3, 3] == 2 and ranks[0, 29] == 0


def test_cells_closer_than_merge_cells_join_one_region():
    mask = np.zeros((5, 12), bool)
    mask[2, [1, 2, 4, 5, 9, 10]] = True  # gaps of 1 and 3 cells
    assert group_cells(mask, RegionConfig(merge_cells=1, min_cells=1))[1] == 2
    assert group_cells(mask, RegionConfig(merge_cells=2, min_cells=1))[1] == 1
    assert group_cells(mask, RegionConfig(merge_cells=0, min_cells=1))[1] == 3


def test_region_precision_and_recall_known_answer():
    score, flags = blocks()
    _, ranks = flag_regions(score, flags, 0.5, CONFIG)
    truth = np.zeros_like(flags)
    truth[11, 12:14] = True  # under region 1
    truth[16, 26] = True  # under region 3 (a single cell: min_cells drops it as a defect region)
    truth[16:18, 0:3] = True  # a defect region nobody flagged
    precision, recall, n, n_truth = ranked_precision_recall(ranks, truth, CONFIG)
    assert (n, n_truth) == (3, 2)
    np.testing.assert_allclose(precision, [1.0, 0.5, 2 / 3])
    np.testing.assert_allclose(recall, [0.5, 0.5, 0.5])
    whole = region_scores(ranks, truth, CONFIG)
    assert (whole.precision, whole.recall, whole.regions) == pytest.approx((2 / 3, 0.5, 3))
    assert region_scores(ranks, truth, CONFIG, top=1).precision == 1.0
    assert precision_at_recall(precision, recall, 0.5) == 1.0
    assert math.isnan(precision_at_recall(precision, recall, 0.8))


def test_no_flags_no_regions():
    regions, ranks = flag_regions(np.zeros((4, 4)), np.zeros((4, 4), bool), 0.0, CONFIG)
    assert regions == [] and not ranks.any()
    truth = np.ones((4, 4), bool)
    scores = region_scores(ranks, truth, CONFIG)
    assert math.isnan(scores.precision) and scores.recall == 0.0 and scores.defect_regions == 1
