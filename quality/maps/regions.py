"""Suspicious regions of a map: flagged cells grouped, ranked and scored against the truth.

A list of cells is not something a mapping engineer can work through; a short list of
places is. :func:`flag_regions` groups flagged cells into regions: cells closer than
``merge_cells`` (an 8-connected component after a dilation by that radius) belong to one
region, regions of fewer than ``min_cells`` flagged cells are dropped, and the rest are
ranked by their *mass*, the sum over their cells of the score above the threshold (a
large, strongly flagged region first). Each region has its area, bounding box, peak and
mass.

:func:`region_scores` compares regions with a ground-truth mask: a flagged region is a
true detection if it overlaps a defect cell (precision), a defect region (the defect
mask's cells grouped the same way) is found if a flagged region overlaps it (recall).
:func:`ranked_precision_recall` gives the same along the ranked list (the top 1, 2, ...
regions), and the best precision at a required recall.

Cells and boxes are in grid indices, row 0 at the bottom (the convention of
:class:`~worlds.grid.OccupancyGrid`); boxes are half-open ``(row0, col0, row1, col1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from worlds.config import Count, NonNegativeInt, stage


@stage("regions")
class RegionConfig:
    """How flagged cells are grouped into regions.

    Args:
        merge_cells: Flagged cells closer than this (cells, Chebyshev) join one region.
        min_cells: Regions with fewer flagged cells are dropped (isolated flags are noise).
    """

    merge_cells: NonNegativeInt = 3
    min_cells: Count = 10


@dataclass(frozen=True)
class Region:
    """One connected group of flagged cells.

    Args:
        rank: 1 for the region of the largest mass.
        mass: Sum of ``score - threshold`` over its flagged cells.
        peak: Its largest cell score.
        area_cells: Number of flagged cells.
        box: ``(row0, col0, row1, col1)`` half-open bounding box of its flagged cells.
    """

    rank: int
    mass: float
    peak: float
    area_cells: int
    box: tuple[int, int, int, int]


@dataclass(frozen=True)
class RegionScores:
    """Region-level detection scores; NaN where undefined (no region or no defect)."""

    precision: float
    recall: float
    regions: int
    defect_regions: int


def group_cells(mask: NDArray[np.bool_], config: RegionConfig) -> tuple[NDArray[np.int64], int]:
    """``(H, W)`` labels 1..n of the groups of ``mask``'s cells (0 elsewhere) and n.

    Cells closer than ``merge_cells`` share a group; groups of fewer than ``min_cells``
    cells are dropped and the others renumbered in order of first appearance.
    """
    if config.merge_cells > 0:
        size = 2 * config.merge_cells + 1
        joined = ndimage.binary_dilation(mask, structure=np.ones((size, size), bool))
    else:
        joined = mask
    labels, n = ndimage.label(joined, structure=np.ones((3, 3), bool))
    labels = np.where(mask, labels, 0)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    keep = sizes >= config.min_cells
    keep[0] = False
    renumber = np.zeros(n + 1, np.int64)
    renumber[keep] = np.arange(1, np.count_nonzero(keep) + 1)
    return renumber[labels], int(np.count_nonzero(keep))


def flag_regions(
    score: NDArray[np.floating],
    flags: NDArray[np.bool_],
    threshold: float,
    config: RegionConfig | None = None,
) -> tuple[list[Region], NDArray[np.int64]]:
    """The regions of the flagged cells, ranked by mass.

    Args:
        score: ``(H, W)`` per-cell score.
        flags: ``(H, W)`` bool flagged cells (``score > threshold`` usually).
        threshold: The flag threshold (the mass counts the score above it).
        config: Grouping.

    Returns:
        The regions, best first, and ``(H, W)`` labels: the region's rank at its cells,
        0 elsewhere.
    """
    config = config or RegionConfig()
    labels, n = group_cells(flags, config)
    if n == 0:
        return [], labels
    index = np.arange(1, n + 1)
    excess = np.where(labels > 0, score - threshold, 0.0).astype(float)
    mass = ndimage.sum_labels(excess, labels, index)
    peak = ndimage.maximum(score, labels, index)
    area = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    slices = ndimage.find_objects(labels)
    order = np.argsort(-mass, kind="stable")
    rank_of = np.zeros(n + 1, np.int64)
    rank_of[order + 1] = np.arange(1, n + 1)
    regions = [
        Region(
            rank=int(rank),
            mass=float(mass[i]),
            peak=float(peak[i]),
            area_cells=int(area[i]),
            box=(slices[i][0].start, slices[i][1].start, slices[i][0].stop, slices[i][1].stop),
        )
        for rank, i in enumerate(order, start=1)
    ]
    return regions, rank_of[labels]


def region_scores(
    ranks: NDArray[np.int64],
    mask: NDArray[np.bool_],
    config: RegionConfig | None = None,
    top: int | None = None,
) -> RegionScores:
    """Precision and recall of ranked regions against a defect mask.

    Args:
        ranks: ``(H, W)`` region ranks (:func:`flag_regions`), 0 outside regions.
        mask: ``(H, W)`` bool defect cells.
        config: Grouping of the defect cells into defect regions (as for the flags).
        top: Count only the regions of rank <= ``top``; ``None`` counts all.
    """
    precision, recall, n, truth = ranked_precision_recall(ranks, mask, config)
    if top is not None:
        n = min(n, top)
    if n == 0:
        return RegionScores(math.nan, 0.0 if truth else math.nan, 0, truth)
    return RegionScores(float(precision[n - 1]), float(recall[n - 1]), n, truth)


def ranked_precision_recall(
    ranks: NDArray[np.int64], mask: NDArray[np.bool_], config: RegionConfig | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], int, int]:
    """Region precision and recall of the top 1, 2, ..., n regions.

    Returns:
        ``(n,)`` precision and ``(n,)`` recall (NaN recall without defect regions), the
        number of regions n and the number of defect regions.
    """
    config = config or RegionConfig()
    n = int(ranks.max(initial=0))
    truth, n_truth = group_cells(mask, config)
    hit = np.zeros(n + 1, bool)
    hit[np.unique(ranks[mask & (ranks > 0)])] = True
    precision = np.cumsum(hit[1:]) / np.arange(1, n + 1)
    # The best (smallest) rank overlapping each defect region: found from that rank on.
    both = (truth > 0) & (ranks > 0)
    first = np.full(n_truth + 1, n + 1, np.int64)
    np.minimum.at(first, truth[both], ranks[both])
    found = np.bincount(first[1:], minlength=n + 2)[1 : n + 1]
    recall = np.cumsum(found) / n_truth if n_truth else np.full(n, math.nan)
    return precision, recall, n, n_truth


def precision_at_recall(
    precision: NDArray[np.float64], recall: NDArray[np.float64], required: float
) -> float:
    """Best precision of a top-k list whose recall is at least ``required`` (NaN if none)."""
    ok = recall >= required
    return float(precision[ok].max()) if ok.any() else math.nan
