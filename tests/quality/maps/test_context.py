"""The 3 x 3 context model behind the scene-normalised score, and the per-map threshold."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import room_grid

from quality.maps.context import (
    ContextModel,
    classes,
    contexts,
    fit_context_model,
    robust_threshold,
)
from worlds.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid


def test_contexts_count_occupied_and_unknown_neighbours_with_the_border_unknown():
    cells = np.array([[FREE, OCCUPIED, FREE], [UNKNOWN, FREE, OCCUPIED], [FREE, FREE, FREE]])
    grid = OccupancyGrid(cells, 0.1)
    ctx = contexts(grid)
    assert ctx[1, 1] == 9 * 2 + 1  # two occupied, one unknown neighbour
    assert ctx[0, 0] == 9 * 1 + 5 + 1  # corner: five neighbours beyond the border
    np.testing.assert_array_equal(classes(grid)[1], [2, 0, 1])


def test_fitted_probabilities_are_smoothed_counts():
    grid = room_grid()
    model = fit_context_model(grid)
    np.testing.assert_allclose(np.exp(model.log_prob).sum(axis=1), 1.0)
    # Free cells with free neighbours only are the commonest context: almost surely free.
    assert np.exp(model.log_prob[0, 0]) > 0.99
    loss = model.loss(grid)
    assert loss.shape == grid.shape and loss.dtype == np.float32
    # A cell of a class never seen in its context costs the most.
    flat = ContextModel(np.log(np.full((81, 3), 1 / 3)))
    np.testing.assert_allclose(flat.loss(grid), np.log(3.0), rtol=1e-6)


def test_robust_threshold_ignores_the_tail():
    rng = np.random.default_rng(0)
    bulk = rng.normal(1.0, 0.5, 10_000)
    with_tail = np.concatenate([bulk, np.full(200, 50.0)])
    domain = np.ones(with_tail.shape, bool)
    t = robust_threshold(with_tail, domain, 3.0)
    assert t == pytest.approx(1.0 + 3.0 * 0.5, abs=0.1)
    assert robust_threshold(bulk, np.ones(bulk.shape, bool), 3.0) == pytest.approx(t, abs=0.1)
