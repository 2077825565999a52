"""Start/goal pairs of a comparison on any map, and the automatic tour of a map without routes."""

import numpy as np
import pytest
from helpers import building_grid

from planners import CostGrid
from testbed.experiments.places import resolve_pairs, tour_path, tour_places
from testbed.experiments.spec import PlacesSpec
from testbed.studies.compare import CompareConfig
from worlds import InputError, OccupancyGrid
from worlds.catalog import resolve_world
from worlds.places import free_clearance, robot_region

CLEARANCE_M = 0.45


@pytest.fixture(scope="module")
def building(tmp_path_factory):
    path = building_grid().save(tmp_path_factory.mktemp("map") / "building.yaml")
    world = resolve_world(path)
    return world, OccupancyGrid.from_world(world, 0.1)


def test_random_pairs_are_named_seeded_and_checked_by_the_spec(building):
    world, grid = building
    places = PlacesSpec(seed=2, min_separation_m=5.0)
    pairs = resolve_pairs("random:3", world, grid, CLEARANCE_M, places)
    assert [p.name for p in pairs] == ["s0->g0", "s1->g1", "s2->g2"]
    again = resolve_pairs("random:3", world, grid, CLEARANCE_M, places)
    for a, b in zip(pairs, again, strict=True):
        np.testing.assert_array_equal(a.start, b.start)
        assert np.hypot(*(a.goal[:2] - a.start[:2])) >= 5.0
    assert CompareConfig(pairs="random:3").pairs == "random:3"
    with pytest.raises(InputError, match="random:N"):
        CompareConfig(pairs="random:0")


def test_explicit_pairs_are_checked_against_the_map(building):
    world, grid = building
    (pair,) = resolve_pairs(
        (((3.0, 2.5), (11.5, 4.0, 1.0)),), world, grid, CLEARANCE_M, PlacesSpec()
    )
    assert pair.name == "start->goal"
    np.testing.assert_array_equal(pair.goal, [11.5, 4.0, 1.0])
    with pytest.raises(InputError, match=r"field 'goal'.*unknown space"):
        resolve_pairs((((3.0, 2.5), (3.0, 6.0)),), world, grid, CLEARANCE_M, PlacesSpec())


def test_a_map_without_pairs_says_how_to_give_them(building):
    world, grid = building
    with pytest.raises(InputError, match="random:N"):
        resolve_pairs(None, world, grid, CLEARANCE_M, PlacesSpec())


def test_the_tour_starts_at_the_most_open_spot_and_every_leg_is_collision_free(building):
    _, grid = building
    places = PlacesSpec(tour_points=3, tour_radius_m=20.0)
    stops = tour_places(grid, CLEARANCE_M, places)
    assert len(stops) == 3
    region = robot_region(grid, CLEARANCE_M)
    first = grid.world_to_cell(stops[0])
    clearance = free_clearance(grid)
    assert clearance[first[1], first[0]] == clearance[region].max()
    # Farthest-point order: the second stop is the farthest candidate from the first.
    assert np.hypot(*(stops[1] - stops[0])) > 6.0
    path = tour_path(grid, CLEARANCE_M, places)
    np.testing.assert_allclose(path[0], stops[0])
    np.testing.assert_allclose(path[-1], stops[-1])
    cost_grid = CostGrid.build(grid, None, 0.0, CLEARANCE_M)
    assert cost_grid.path_free(cost_grid.to_grid(path))
    np.testing.assert_array_equal(path, tour_path(grid, CLEARANCE_M, places))
    near = tour_places(grid, CLEARANCE_M, PlacesSpec(tour_points=3, tour_radius_m=1.0))
    assert (np.hypot(*(near - near[0]).T) <= 1.0).all()
