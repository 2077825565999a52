"""Boxes to cells: the block fill of unrotated boxes is the exact point-in-box test."""

import numpy as np

from worlds import OccupancyGrid, World
from worlds.rasterise import box_cover
from worlds.world import UNKNOWN_KIND, Box, boxes_contain


def test_box_cover_matches_point_in_box_tests_including_edges_on_cell_centres():
    rng = np.random.default_rng(0)
    res = 0.1
    # Centres and sides on multiples of half a cell: many box edges pass exactly through
    # cell centres, where only the exact test (boundary included) decides.
    boxes = tuple(
        Box(
            float(rng.integers(10, 190) * res / 2),
            float(rng.integers(10, 110) * res / 2),
            float(rng.choice([0.0, 0.0, 0.3, np.pi])),
            float(rng.integers(1, 30) * res / 2),
            float(rng.integers(1, 30) * res / 2),
            str(rng.choice(["wall", UNKNOWN_KIND])),
        )
        for _ in range(60)
    )
    world = World("boxes", (-1.0, -1.0, 11.0, 7.0), boxes)
    grid = OccupancyGrid(np.zeros((80, 120), np.int8), res, np.array([-1.0, -1.0, 0.0]))
    centres = grid.cell_centers()
    occupied, unknown = box_cover(world, centres, res)
    rows = world.box_array()
    rows[:, 3:5] = np.maximum(rows[:, 3:5], res)
    inside = boxes_contain(rows, centres.reshape(-1, 2)).reshape(len(rows), 80, 120)
    kinds = np.array([b.kind == UNKNOWN_KIND for b in boxes])
    np.testing.assert_array_equal(occupied, inside[~kinds].any(axis=0))
    np.testing.assert_array_equal(unknown, inside[kinds].any(axis=0))
    assert occupied.any() and unknown.any()
