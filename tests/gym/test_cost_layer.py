"""Cost layers: the cell under each point, the outside value, a grid's geometry."""

import numpy as np
import pytest

from testbed.gym.cost_layer import CostLayer
from worlds.grid import OccupancyGrid


def test_cost_layer_reads_the_cell_under_each_point():
    values = np.arange(12, dtype=float).reshape(3, 4) / 11.0
    layer = CostLayer(values, 0.5, np.array([1.0, 2.0, 0.0]), outside=0.25)
    pts = np.array([[1.1, 2.1], [2.9, 2.1], [1.6, 3.4], [0.0, 0.0], [3.1, 2.5]])
    np.testing.assert_allclose(layer(pts), [values[0, 0], values[0, 3], values[2, 1], 0.25, 0.25])
    grid = OccupancyGrid(np.zeros((3, 4), np.int8), 0.5, np.array([1.0, 2.0, 0.0]))
    np.testing.assert_array_equal(CostLayer.on(grid, values)(pts)[:3], layer(pts)[:3])


@pytest.mark.numerics
def test_cost_at_one_point_is_the_layers_value_bit_for_bit():
    # Bit for bit on purpose: a cost is a lookup (the cell under the point, a discrete
    # outcome), and both paths reach the cell through the same cos and sin (numpy's, taken
    # once) and the same correctly rounded operations in one order, equal on every CPU;
    # points on the cell edges check exactly that. A tolerance would only accept the same
    # cell's value.
    rng = np.random.default_rng(0)
    values = rng.uniform(0.0, 1.0, (7, 9))
    for origin in ([1.0, 2.0, 0.0], [-0.3, 0.7, 0.4]):
        layer = CostLayer(values, 0.5, np.array(origin), outside=0.25)
        # Random points around and outside the layer, and points on the cell edges.
        edges = np.array(origin[:2]) + 0.5 * rng.integers(-2, 12, (200, 2))
        pts = np.vstack([rng.uniform(-2.0, 8.0, (500, 2)), edges])
        expected = layer(pts)
        assert {0.25} < set(expected.tolist())  # some outside, some inside
        assert [layer.at(x, y) for x, y in pts.tolist()] == expected.tolist()
