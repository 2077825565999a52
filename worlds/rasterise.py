"""Boxes to cells and back: how worlds and occupancy grids turn into each other.

:func:`box_cover` finds the cells whose centre lies in a world's boxes (what
:meth:`~worlds.grid.OccupancyGrid.from_world` rasterises); :func:`merged_boxes` covers a
grid's cells with few boxes (what :meth:`~worlds.grid.OccupancyGrid.to_world` builds).
World frame, metres; cells ``[iy, ix]`` with row 0 at the bottom.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from worlds.se2 import transform_points
from worlds.world import UNKNOWN_KIND, Box, World, boxes_contain


def box_cover(
    world: World, centres: NDArray[np.float64], resolution_m: float
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """``(occupied, unknown)`` ``(H, W)`` masks of the cells whose centre lies in a box.

    ``unknown`` marks boxes of kind :data:`~worlds.world.UNKNOWN_KIND`, ``occupied`` all
    others; boxes thinner than a cell are widened to one cell so that no wall vanishes.

    Args:
        world: The boxes.
        centres: ``(H, W, 2)`` cell centres of an unrotated grid with its lower-left
            corner at the world bounds' ``(x_min, y_min)``.
        resolution_m: Cell side (m).
    """
    h, w = centres.shape[:2]
    x0, y0 = world.bounds[:2]
    boxes = world.box_array()
    boxes[:, 3:5] = np.maximum(boxes[:, 3:5], resolution_m)
    unknown_box = np.array([b.kind == UNKNOWN_KIND for b in world.obstacles], bool)
    marks = {False: np.zeros((h, w), bool), True: np.zeros((h, w), bool)}
    # Unrotated boxes cover a block of cells each: filled at once (a map's thousands).
    aligned = (np.cos(boxes[:, 2]) == 1.0) & (np.sin(boxes[:, 2]) == 0.0)
    for kind in (False, True):
        pick = aligned & (unknown_box == kind)
        marks[kind] |= _aligned_cover(boxes[pick], centres[0, :, 0], centres[:, 0, 1], (h, w))
    for box, is_unknown in zip(boxes[~aligned], unknown_box[~aligned], strict=True):
        # Test only the cells under the box's axis-aligned bounds: a loop over boxes,
        # not cells.
        c, s = abs(np.cos(box[2])), abs(np.sin(box[2]))
        reach = 0.5 * np.array([c * box[3] + s * box[4], s * box[3] + c * box[4]])
        lo = np.floor((box[:2] - reach - (x0, y0)) / resolution_m).astype(int) - 1
        hi = np.ceil((box[:2] + reach - (x0, y0)) / resolution_m).astype(int) + 1
        ix0, iy0 = np.maximum(lo, 0)
        ix1, iy1 = np.minimum(hi, (w, h))
        if ix1 <= ix0 or iy1 <= iy0:
            continue
        window = centres[iy0:iy1, ix0:ix1].reshape(-1, 2)
        inside = boxes_contain(box[None, :], window)[0]
        marks[bool(is_unknown)][iy0:iy1, ix0:ix1] |= inside.reshape(iy1 - iy0, ix1 - ix0)
    return marks[False], marks[True]


def _aligned_cover(
    boxes: NDArray[np.float64],
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    shape: tuple[int, int],
) -> NDArray[np.bool_]:
    """``(H, W)`` cells whose centre lies in one of the unrotated ``boxes``.

    The same test as :func:`~worlds.world.boxes_contain` (``|centre - box centre| <= half
    side`` per axis, exact in floating point), for all boxes at once: per axis the cells
    inside form one run, found by a sorted search and settled on the exact test, and the
    runs are painted with a 2-D difference array.

    Args:
        boxes: ``(K, 5)`` rows with yaw 0.
        xs, ys: The cell centres' world x per column and y per row (increasing).
        shape: ``(H, W)``.
    """
    h, w = shape
    if len(boxes) == 0:
        return np.zeros(shape, bool)

    def run(centres: NDArray[np.float64], mid: NDArray, half: NDArray) -> tuple[NDArray, NDArray]:
        n = len(centres)
        inside = lambda i: np.abs(centres[np.clip(i, 0, n - 1)] - mid) <= half  # noqa: E731
        lo = np.searchsorted(centres, mid - half) - 1
        hi = np.searchsorted(centres, mid + half, side="right")
        for _ in range(3):  # the search is off by at most a cell either way
            lo = np.where((lo < 0) | ~inside(lo), lo + 1, lo)
            hi = np.where((hi >= n) | ~inside(hi), hi - 1, hi)
        for _ in range(2):
            lo = np.where((lo > 0) & inside(lo - 1), lo - 1, lo)
            hi = np.where((hi < n - 1) & inside(hi + 1), hi + 1, hi)
        return np.clip(lo, 0, n), np.clip(hi + 1, 0, n)  # half-open [lo, hi)

    ix0, ix1 = run(xs, boxes[:, 0], boxes[:, 3] / 2.0)
    iy0, iy1 = run(ys, boxes[:, 1], boxes[:, 4] / 2.0)
    ok = (ix1 > ix0) & (iy1 > iy0)
    ix0, ix1, iy0, iy1 = ix0[ok], ix1[ok], iy0[ok], iy1[ok]
    diff = np.zeros((h + 1, w + 1), np.int64)
    np.add.at(diff, (iy0, ix0), 1)
    np.add.at(diff, (iy0, ix1), -1)
    np.add.at(diff, (iy1, ix0), -1)
    np.add.at(diff, (iy1, ix1), 1)
    return diff.cumsum(axis=0).cumsum(axis=1)[:h, :w] > 0


def merged_boxes(
    solid: NDArray[np.bool_], resolution_m: float, origin: NDArray[np.float64], kind: str
) -> tuple[Box, ...]:
    """Boxes of ``kind`` covering the true cells of ``solid``: row runs merged across rows.

    Args:
        solid: ``(H, W)`` cells to cover, ``[iy, ix]`` with row 0 at the bottom.
        resolution_m: Cell side (m).
        origin: ``(3,)`` pose of the lower-left corner of cell ``[0, 0]``, world frame.
        kind: The boxes' kind.
    """
    h, w = solid.shape
    padded = np.zeros((h, w + 2), np.int8)
    padded[:, 1:-1] = solid
    edges = np.diff(padded, axis=1)
    start_rows, start_cols = np.nonzero(edges == 1)
    _, end_cols = np.nonzero(edges == -1)  # same row order as the starts
    # Group runs by column span, then by consecutive rows: each group is one rectangle.
    order = np.lexsort((start_rows, end_cols, start_cols))
    rows, c0, c1 = start_rows[order], start_cols[order], end_cols[order]
    new_rect = np.ones(len(rows), bool)
    new_rect[1:] = (c0[1:] != c0[:-1]) | (c1[1:] != c1[:-1]) | (rows[1:] != rows[:-1] + 1)
    rect_id = np.cumsum(new_rect) - 1
    first = np.nonzero(new_rect)[0]
    n_rows = np.bincount(rect_id) if len(rect_id) else np.zeros(0, np.int64)
    r0, col0, col1 = rows[first], c0[first], c1[first]
    res = resolution_m
    centres_grid = np.stack([(col0 + col1) / 2.0 * res, (r0 + n_rows / 2.0) * res], axis=-1)
    centres = transform_points(origin, centres_grid.reshape(-1, 2))
    yaw = float(origin[2])
    return tuple(
        Box(float(cx), float(cy), yaw, float(lx), float(ly), kind)
        for (cx, cy), lx, ly in zip(centres, (col1 - col0) * res, n_rows * res, strict=True)
    )
