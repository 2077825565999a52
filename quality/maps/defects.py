"""Map defects with ground truth, simple baselines and scores for map-quality detectors.

A reference-free detector (the patch VAE of :mod:`quality.maps.vae`) gives every cell a
suspicion score. To measure it, defects are injected into clean maps where the damaged
cells are known:

* ``doubled_walls``: a rotated and shifted copy of a sub-map is laid over the map, so its
  walls appear twice (a registration error or a missed loop closure);
* ``thickened_walls``: walls dilated by a few cells (a blurred, badly tuned map);
* ``missing_walls``: wall segments erased to free space;
* ``speckle``: isolated occupied cells sprinkled over free space (sensor noise);
* ``unexplored``: an elliptic blob of known cells turned unknown (a partly explored area).

Each injection returns the damaged grid and a mask of the cells it changed. Scores are
per cell: ROC-AUC and average precision of a score map against the mask, and IoU of a
flagged mask. They are computed over the *evaluation domain*, the cells known in the clean
or the damaged map, so the sea of unknown cells around a real map does not inflate them.

Baselines: two local scores (occupied proportion and Harris-corner density in a window),
and the global, no-ground-truth metrics of Filatov et al. ("2D SLAM quality evaluation
methods", 2017): occupied proportion, corner count and enclosed areas, one number per map.

Everything here is numpy/scipy (and scikit-learn for the scores); no torch.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, field_validator
from scipy import ndimage

from worlds.config import Count, PositiveFloat, Probability, Real, stage
from worlds.errors import InputError
from worlds.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

DEFECTS = ("doubled_walls", "thickened_walls", "missing_walls", "speckle", "unexplored")

# Harris detector: the usual sensitivity k, a Gaussian window of about one cell, and a
# response threshold relative to the strongest corner (a wall corner of a clean map).
HARRIS_K = 0.05
HARRIS_SIGMA_CELLS = 1.0
HARRIS_RELATIVE_THRESHOLD = 0.1


@stage("defects")
class DefectConfig:
    """How many defects to inject, where and how strong. Sizes are in cells.

    Args:
        regions: Damaged regions per map (fewer when the map has fewer eligible places).
        region_cells: Side of a square region.
        min_occupied: A region needs at least this fraction of occupied cells (so that
            it holds walls to double, thicken or erase).
        max_unknown: ... and at most this fraction of unknown cells.
        shift_cells: Range of the shift of the doubled copy (length of the offset).
        rotation_deg: Largest rotation of the doubled copy (either sign).
        thicken_cells: Dilation radius of thickened walls.
        gap_cells: Side of the square erased around a wall cell for a missing segment.
        speckle_density: Probability that a free cell of a speckled region turns occupied.
        blob_radius_cells: Range of the semi-axes of an unexplored blob.
    """

    regions: Count = 6
    region_cells: Count = 48
    min_occupied: Probability = 0.03
    max_unknown: Probability = 0.5
    shift_cells: tuple[PositiveFloat, PositiveFloat] = (5.0, 10.0)
    rotation_deg: Real = 3.0
    thicken_cells: Count = 2
    gap_cells: Count = 20
    speckle_density: Annotated[Real, Field(gt=0.0, le=1.0)] = 0.04
    blob_radius_cells: tuple[PositiveFloat, PositiveFloat] = (8.0, 16.0)

    @field_validator("shift_cells", "blob_radius_cells")
    @classmethod
    def _low_to_high(cls, value: tuple[float, float]) -> tuple[float, float]:
        if not value[0] <= value[1]:
            raise ValueError("need low <= high")
        return value


@dataclass(frozen=True, eq=False)
class DefectedMap:
    """A clean map with one kind of injected defect.

    Args:
        defect: One of :data:`DEFECTS`.
        grid: The damaged map.
        mask: ``(H, W)`` bool, the cells the injection changed (the ground truth).
        regions: ``(K, 4)`` int ``(row0, col0, row1, col1)`` of the damaged regions
            (half-open, row 0 at the bottom as in the grid).
    """

    defect: str
    grid: OccupancyGrid
    mask: NDArray[np.bool_]
    regions: NDArray[np.int64]


@dataclass(frozen=True)
class CellScores:
    """Per-cell detection scores of one score map against one ground-truth mask.

    ``auroc`` and ``average_precision`` rank the score map; ``iou`` compares the flagged
    mask. NaN where undefined (no positive or no negative cell in the domain).
    """

    auroc: float
    average_precision: float
    iou: float


@dataclass(frozen=True)
class FilatovMetrics:
    """Global no-ground-truth metrics of a map (Filatov et al. 2017).

    Args:
        occupied_proportion: Occupied cells over known (occupied + free) cells.
        corner_count: Harris corners of the occupied layer.
        enclosed_areas: Connected regions of non-occupied cells that walls close off
            from the map border.
    """

    occupied_proportion: float
    corner_count: int
    enclosed_areas: int


def inject_defect(
    grid: OccupancyGrid,
    defect: str,
    rng: np.random.Generator,
    config: DefectConfig | None = None,
) -> DefectedMap:
    """Inject ``config.regions`` defects of one kind into a copy of ``grid``.

    Args:
        grid: The clean map (not modified).
        defect: One of :data:`DEFECTS`.
        rng: Source of all randomness (regions, shifts, angles, speckle).
        config: Sizes and strengths; the defaults suit 0.05 m cells.

    Raises:
        InputError: Unknown defect name, or no region of the map holds walls.
    """
    config = config or DefectConfig()
    if defect not in _INJECTORS:
        raise InputError(
            f"unknown defect {defect!r}", field="defect", hint=f"use one of {', '.join(DEFECTS)}"
        )
    regions = pick_regions(grid, config, rng)
    cells = _INJECTORS[defect](grid.cells, regions, rng, config)
    mask = cells != grid.cells
    return DefectedMap(defect, OccupancyGrid(cells, grid.resolution_m, grid.origin), mask, regions)


def pick_regions(
    grid: OccupancyGrid, config: DefectConfig, rng: np.random.Generator
) -> NDArray[np.int64]:
    """Non-overlapping square regions that hold walls, chosen at random.

    The map is tiled into squares of ``config.region_cells`` with a gap of half a
    region between them (so no two defects touch); tiles with enough occupied and few
    enough unknown cells are eligible, and ``config.regions`` of them are drawn.

    Returns:
        ``(K, 4)`` int ``(row0, col0, row1, col1)``, K <= ``config.regions``.

    Raises:
        InputError: The map is smaller than one region, or no tile is eligible.
    """
    s = config.region_cells
    h, w = grid.shape
    if h < s or w < s:
        raise InputError(
            f"map of {w} x {h} cells is smaller than one defect region ({s} cells)",
            field="region_cells",
            hint="use a larger map or a smaller region_cells",
        )
    step = s + s // 2
    rows = np.arange(0, h - s + 1, step)
    cols = np.arange(0, w - s + 1, step)
    r0, c0 = (a.ravel() for a in np.meshgrid(rows, cols, indexing="ij"))
    occupied = window_sums(grid.occupied, r0, c0, s) / s**2
    unknown = window_sums(grid.unknown, r0, c0, s) / s**2
    eligible = np.flatnonzero((occupied >= config.min_occupied) & (unknown <= config.max_unknown))
    if eligible.size == 0:
        raise InputError(
            f"no {s} x {s} region of the map has >= {config.min_occupied:.0%} occupied and "
            f"<= {config.max_unknown:.0%} unknown cells",
            field="min_occupied",
            hint="use a map with walls, or lower min_occupied",
        )
    chosen = np.sort(rng.choice(eligible, size=min(config.regions, eligible.size), replace=False))
    return np.stack([r0[chosen], c0[chosen], r0[chosen] + s, c0[chosen] + s], axis=1)


def window_sums(
    mask: NDArray[np.bool_], rows: NDArray[np.int64], cols: NDArray[np.int64], size: int
) -> NDArray[np.int64]:
    """Number of true cells in ``size x size`` windows with lower-left corners ``(rows, cols)``.

    One summed-area table, then four lookups per window: O(H W + P) for P windows.

    Args:
        mask: ``(H, W)`` bool.
        rows, cols: ``(P,)`` window origins; every window must lie inside the map.
        size: Window side in cells.
    """
    table = np.zeros((mask.shape[0] + 1, mask.shape[1] + 1), np.int64)
    table[1:, 1:] = mask.cumsum(axis=0).cumsum(axis=1)
    r1, c1 = rows + size, cols + size
    return table[r1, c1] - table[rows, c1] - table[r1, cols] + table[rows, cols]


def _region_owner(shape: tuple[int, int], regions: NDArray[np.int64]) -> NDArray[np.int64]:
    """``(H, W)`` index of the ``(K, 4)`` region holding each cell, -1 outside all of them."""
    owner = np.full(shape, -1, np.int64)
    for i, (r0, c0, r1, c1) in enumerate(regions):  # a loop over the few regions
        owner[max(r0, 0) : r1, max(c0, 0) : c1] = i
    return owner


def _double_walls(cells, regions, rng, config):
    """Lay a rotated, shifted copy of each region's occupied cells over the region.

    Each cell of a region looks up, by nearest neighbour, where it comes from under the
    inverse of a rigid motion about the region's centre; copied walls overwrite free and
    unknown cells, as the hits of a misregistered scan would.
    """
    h, w = cells.shape
    k = len(regions)
    angle = np.deg2rad(rng.uniform(-config.rotation_deg, config.rotation_deg, k))
    length = rng.uniform(*config.shift_cells, k)
    direction = rng.uniform(-np.pi, np.pi, k)
    shift = length[:, None] * np.stack([np.sin(direction), np.cos(direction)], axis=1)
    owner = _region_owner(cells.shape, regions)
    rr, cc = np.nonzero(owner >= 0)
    which = owner[rr, cc]
    centre = 0.5 * (regions[:, :2] + regions[:, 2:]).astype(float)
    # Inverse motion: undo the shift, then rotate back about the centre.
    d = np.stack([rr, cc], axis=1) - centre[which] - shift[which]
    ca, sa = np.cos(-angle[which]), np.sin(-angle[which])
    src_r = np.rint(centre[which, 0] + ca * d[:, 0] - sa * d[:, 1]).astype(np.int64)
    src_c = np.rint(centre[which, 1] + sa * d[:, 0] + ca * d[:, 1]).astype(np.int64)
    ok = (src_r >= 0) & (src_r < h) & (src_c >= 0) & (src_c < w)
    ghost = np.zeros(len(rr), bool)
    ghost[ok] = cells[src_r[ok], src_c[ok]] == OCCUPIED
    out = cells.copy()
    out[rr[ghost], cc[ghost]] = OCCUPIED
    return out


def _thicken_walls(cells, regions, rng, config):
    """Dilate the occupied cells of each region by ``thicken_cells`` (a disc).

    Walls grow to both sides, into free and into unknown cells, as pose and range noise
    blur them in a real map.
    """
    r = config.thicken_cells
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    dilated = ndimage.binary_dilation(cells == OCCUPIED, structure=yy**2 + xx**2 <= r * r)
    out = cells.copy()
    out[dilated & (_region_owner(cells.shape, regions) >= 0)] = OCCUPIED
    return out


def _erase_walls(cells, regions, rng, config):
    """Erase the wall cells of a ``gap_cells`` square around one random wall cell per region."""
    owner = _region_owner(cells.shape, regions)
    rr, cc = np.nonzero((owner >= 0) & (cells == OCCUPIED))
    which = owner[rr, cc]
    # One random wall cell per region: sort by region, random order within, take the first.
    order = np.lexsort((rng.random(len(rr)), which))
    first = order[np.r_[True, which[order][1:] != which[order][:-1]]]
    half = config.gap_cells // 2
    gaps = np.stack([rr[first] - half, cc[first] - half, rr[first] + half, cc[first] + half], 1)
    out = cells.copy()
    out[(_region_owner(cells.shape, gaps) >= 0) & (cells == OCCUPIED)] = FREE
    return out


def _speckle(cells, regions, rng, config):
    """Turn each free cell of the regions occupied with probability ``speckle_density``."""
    hit = rng.random(cells.shape) < config.speckle_density
    out = cells.copy()
    out[hit & (cells == FREE) & (_region_owner(cells.shape, regions) >= 0)] = OCCUPIED
    return out


def _unexplored_blob(cells, regions, rng, config):
    """Turn an elliptic blob of known cells about each region's centre unknown."""
    k = len(regions)
    axes = rng.uniform(*config.blob_radius_cells, (k, 2))
    angle = rng.uniform(0.0, np.pi, k)
    owner = _region_owner(cells.shape, regions)
    rr, cc = np.nonzero(owner >= 0)
    which = owner[rr, cc]
    centre = 0.5 * (regions[:, :2] + regions[:, 2:]).astype(float)
    dr, dc = rr - centre[which, 0], cc - centre[which, 1]
    ca, sa = np.cos(angle[which]), np.sin(angle[which])
    u, v = ca * dr + sa * dc, -sa * dr + ca * dc
    blob = (u / axes[which, 0]) ** 2 + (v / axes[which, 1]) ** 2 <= 1.0
    out = cells.copy()
    out[rr[blob], cc[blob]] = UNKNOWN
    return out


_INJECTORS: dict[str, Callable[..., NDArray[np.int8]]] = {
    "doubled_walls": _double_walls,
    "thickened_walls": _thicken_walls,
    "missing_walls": _erase_walls,
    "speckle": _speckle,
    "unexplored": _unexplored_blob,
}


def evaluation_domain(clean: OccupancyGrid, damaged: OccupancyGrid) -> NDArray[np.bool_]:
    """``(H, W)`` bool: cells known (free or occupied) in the clean or the damaged map."""
    return ~(clean.unknown & damaged.unknown)


def score_cells(
    score: NDArray[np.floating],
    mask: NDArray[np.bool_],
    domain: NDArray[np.bool_],
    flags: NDArray[np.bool_] | None = None,
) -> CellScores:
    """ROC-AUC and average precision of ``score`` and IoU of ``flags`` against ``mask``.

    Args:
        score: ``(H, W)`` per-cell suspicion, larger = more suspicious.
        mask: ``(H, W)`` bool ground truth (the defect's cells).
        domain: ``(H, W)`` bool, the cells that count.
        flags: ``(H, W)`` bool flagged cells; ``None`` gives ``iou = nan``.
    """
    from sklearn.metrics import average_precision_score, roc_auc_score

    y = mask[domain]
    s = score[domain]
    if y.all() or not y.any():
        auroc = ap = math.nan
    else:
        auroc = float(roc_auc_score(y, s))
        ap = float(average_precision_score(y, s))
    iou = math.nan
    if flags is not None:
        f = flags[domain]
        union = np.count_nonzero(f | y)
        iou = np.count_nonzero(f & y) / union if union else math.nan
    return CellScores(auroc, ap, float(iou))


def percentile_threshold(
    score: NDArray[np.floating], domain: NDArray[np.bool_], percentile: float
) -> float:
    """The ``percentile`` of ``score`` over ``domain``: a flag threshold from a clean map."""
    if not 0.0 <= percentile <= 100.0:
        raise InputError(f"must be in [0, 100], got {percentile!r}", field="percentile")
    if not domain.any():
        raise InputError("the map has no known cell to calibrate a threshold on", field="map")
    return float(np.percentile(score[domain], percentile))


def local_occupied_proportion(grid: OccupancyGrid, window_cells: int) -> NDArray[np.float64]:
    """``(H, W)`` fraction of occupied cells in a ``window_cells`` square around each cell."""
    return ndimage.uniform_filter(
        grid.occupied.astype(float), size=window_cells, mode="constant", cval=0.0
    )


def harris_corners(grid: OccupancyGrid) -> NDArray[np.bool_]:
    """``(H, W)`` bool Harris corners of the occupied layer.

    The response ``det(M) - k trace(M)^2`` of the Gaussian-smoothed structure tensor of
    the occupied mask; corners are its 3x3 local maxima above a fraction of the largest
    response. A map without occupied cells has no corner.
    """
    image = grid.occupied.astype(float)
    gy = ndimage.sobel(image, axis=0)
    gx = ndimage.sobel(image, axis=1)
    sxx = ndimage.gaussian_filter(gx * gx, HARRIS_SIGMA_CELLS)
    syy = ndimage.gaussian_filter(gy * gy, HARRIS_SIGMA_CELLS)
    sxy = ndimage.gaussian_filter(gx * gy, HARRIS_SIGMA_CELLS)
    response = sxx * syy - sxy**2 - HARRIS_K * (sxx + syy) ** 2
    top = response.max()
    if top <= 0.0:
        return np.zeros(grid.shape, bool)
    peaks = response == ndimage.maximum_filter(response, size=3)
    return peaks & (response > HARRIS_RELATIVE_THRESHOLD * top)


def local_corner_density(grid: OccupancyGrid, window_cells: int) -> NDArray[np.float64]:
    """``(H, W)`` Harris corners per cell in a ``window_cells`` square around each cell."""
    return ndimage.uniform_filter(
        harris_corners(grid).astype(float), size=window_cells, mode="constant", cval=0.0
    )


def filatov_metrics(grid: OccupancyGrid) -> FilatovMetrics:
    """Occupied proportion, corner count and enclosed areas of a map (no ground truth).

    Enclosed areas are the 8-connected components of non-occupied (free or unknown)
    cells that do not reach the map border: regions that walls close off completely.
    Doubled walls close spurious slivers; missing walls open rooms up.
    """
    known = np.count_nonzero(~grid.unknown)
    occupied = np.count_nonzero(grid.occupied)
    labels, n = ndimage.label(~grid.occupied, structure=np.ones((3, 3), bool))
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    enclosed = n - np.count_nonzero(border)
    return FilatovMetrics(
        occupied_proportion=occupied / known if known else math.nan,
        corner_count=int(np.count_nonzero(harris_corners(grid))),
        enclosed_areas=int(enclosed),
    )
