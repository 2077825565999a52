"""Layers from a map of dynamics: the occlusion's known answer for a uniform crowd, zero and
monotone cases, the combination rule, planner layers on a grid, and a map that misses it."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import box_world

from quality.alignability.layers import layer_cells
from quality.dynamics.layers import (
    PERSON_RADIUS_M,
    combined_cost,
    occlusion_layer,
    planner_layer,
)
from quality.dynamics.mod import MapOfDynamics
from worlds import LidarSpec, OccupancyGrid
from worlds.errors import InputError
from worlds.raycast import raycast

LIDAR = LidarSpec(beams=90, max_range_m=6.0)


def uniform_map(density, origin=(-1.0, -1.0), shape=(12, 14), heading=0.0):
    """A 1 m map with ``density`` people/m² everywhere, one flow at ``heading``."""
    h, w = shape
    watched = np.full(shape, 100.0)
    weights = np.zeros((h, w, 1))
    weights[..., 0] = 1.0
    means = np.zeros((h, w, 1, 2))
    means[..., 0, 0] = heading
    return MapOfDynamics(
        origin_xy=np.array(origin),
        resolution_m=1.0,
        observation_time_s=watched,
        passages=np.full(shape, 10.0),
        person_seconds=np.full(shape, density * 100.0),
        weights=weights,
        means=means,
        covs=np.zeros((h, w, 1, 2, 2)),
        motion_ratio=np.ones(shape),
        observation_ratio=np.ones(shape),
    )


@pytest.fixture(scope="module")
def grid():
    return OccupancyGrid.from_world(box_world(), 0.1)


def test_occlusion_of_a_uniform_crowd_is_the_poisson_answer(grid):
    rho = 0.2
    occ = occlusion_layer(grid, LIDAR, uniform_map(rho), 1.0)
    centres, free = layer_cells(grid, 1.0)
    poses = np.column_stack([centres[free], np.zeros(free.sum())])
    r = raycast(grid, poses, LIDAR)
    hit = np.isfinite(r) & (r > 0)
    expected = np.where(hit, 1.0 - np.exp(-2 * PERSON_RADIUS_M * rho * np.where(hit, r, 0)), 0)
    expected = expected.sum(1) / hit.sum(1)
    np.testing.assert_allclose(occ[free], expected, rtol=1e-9)
    assert np.isnan(occ[~free]).all()


def test_no_people_hide_nothing_and_more_people_hide_more(grid):
    empty = occlusion_layer(grid, LIDAR, uniform_map(0.0), 1.0)
    sparse = occlusion_layer(grid, LIDAR, uniform_map(0.05), 1.0)
    dense = occlusion_layer(grid, LIDAR, uniform_map(0.5), 1.0)
    free = ~np.isnan(empty)
    assert (empty[free] == 0.0).all()
    assert (sparse[free] > 0).all() and (dense[free] > sparse[free]).all()
    assert (dense[free] <= 1.0).all()


def test_combined_cost_is_the_cost_of_the_scan_that_remains():
    assert combined_cost([0.2, 0.0, 1.0], [0.5, np.nan, 0.3]) == pytest.approx([0.6, 0.0, 1.0])


def test_planner_layers_on_a_grid(grid):
    mod = uniform_map(0.1, heading=np.pi / 2)
    intensity = planner_layer(mod, grid, "intensity")
    assert intensity.shape == grid.shape
    # The map covers x in [-1, 13), y in [-1, 11): the grid's cells inside read 1, others 0.
    inside = mod.cells_of(grid.cell_centers())[1]
    np.testing.assert_array_equal(intensity, np.where(inside, 1.0, 0.0))
    upstream = planner_layer(mod, grid, "upstream")
    assert upstream.shape == (3, *grid.shape)
    np.testing.assert_allclose(upstream[:, inside][:, 0], [1.0, 0.0, 1.0], atol=1e-12)


def test_a_map_that_misses_the_world_is_refused(grid):
    far = uniform_map(0.1, origin=(500.0, 500.0))
    for call in (
        lambda: planner_layer(far, grid, "intensity"),
        lambda: occlusion_layer(grid, LIDAR, far, 1.0),
    ):
        with pytest.raises(InputError, match="misses") as err:
            call()
        assert err.value.field == "dynamics_map"
