"""Cost layers: the cell under each point, the outside value, a grid's geometry."""

import numpy as np

from testbed.gym.cost_layer import CostLayer
from worlds.grid import OccupancyGrid


def test_cost_layer_reads_the_cell_under_each_point():
    values = np.arange(12, dtype=float).reshape(3, 4) / 11.0
    layer = CostLayer(values, 0.5, np.array([1.0, 2.0, 0.0]), outside=0.25)
    pts = np.array([[1.1, 2.1], [2.9, 2.1], [1.6, 3.4], [0.0, 0.0], [3.1, 2.5]])
    np.testing.assert_allclose(layer(pts), [values[0, 0], values[0, 3], values[2, 1], 0.25, 0.25])
    grid = OccupancyGrid(np.zeros((3, 4), np.int8), 0.5, np.array([1.0, 2.0, 0.0]))
    np.testing.assert_array_equal(CostLayer.on(grid, values)(pts)[:3], layer(pts)[:3])
