"""Known space and places on maps: blocked unknown space, places files, points, sampled pairs."""

from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import building_grid

from quality.alignability.layers import layer_cells
from worlds import FREE, OCCUPIED, InputError, OccupancyGrid
from worlds.catalog import resolve_grid, resolve_world
from worlds.grid import known_free_space
from worlds.places import check_point, places_path, robot_region, sample_pairs
from worlds.robot import RobotSpec
from worlds.world import UNKNOWN_KIND

CLEARANCE_M = RobotSpec().planning_radius_m
NARROW_CLEARANCE_M = RobotSpec(planning_margin_m=0.1).planning_radius_m
SHARED_MAPS = (
    "patrolling_sim/DIAG_floor1/DIAG_floor1.yaml",
    "patrolling_sim/DIAG_labs/DIAG_labs.yaml",
    "ipa_coverage_planning/Freiburg79_scan.png",
    "ipa_coverage_planning/Freiburg101_scan.png",
    "ipa_coverage_planning/intel_map.png",
)


@pytest.fixture
def map_yaml(tmp_path) -> Path:
    return building_grid().save(tmp_path / "building.yaml")


def _clearance_to_unfree(grid: OccupancyGrid) -> np.ndarray:
    solid = OccupancyGrid(
        np.where(grid.free, FREE, OCCUPIED).astype(np.int8), grid.resolution_m, grid.origin
    )
    return solid.distance_field


def test_a_map_world_blocks_unknown_space_and_unreachable_islands(map_yaml):
    grid = building_grid()
    world = resolve_world(map_yaml)
    kinds = {b.kind for b in world.obstacles}
    assert kinds == {"map", UNKNOWN_KIND}
    back = OccupancyGrid.from_world(world, grid.resolution_m)
    # Known space survives exactly; the island nothing reaches becomes unknown.
    assert back == known_free_space(grid)
    assert back.free.sum() == grid.free.sum() - 6 * 40
    assert (back.unknown[70:76, 20:60]).all()
    assert known_free_space(back) == back


def test_every_shared_map_evaluates_and_samples_only_known_free_space(shared_data):
    # Sampled at the default clearance (0.45 m) and a smaller one (0.35 m: Freiburg 79's
    # doors are narrower than 0.9 m, so at 0.45 m its largest region is one room, too small
    # for 8 m).
    for name in SHARED_MAPS:
        path = shared_data / "maps" / name
        _, raw = resolve_grid(path, 0.05)
        grid = OccupancyGrid.from_world(resolve_world(path), 0.05)
        centres, evaluated = layer_cells(grid, 0.5)
        assert evaluated.sum() > 100, name
        assert (raw.values_at(centres[evaluated]) == FREE).all(), name
        # Before: every non-occupied centre of the bounding box would be evaluated.
        assert evaluated.sum() < 0.7 * (raw.values_at(centres) != OCCUPIED).sum(), name
        for clearance, separation in ((CLEARANCE_M, 3.0), (NARROW_CLEARANCE_M, 8.0)):
            pairs = sample_pairs(grid, 8, clearance, separation, seed=0)
            ends = pairs[:, :, :2].reshape(-1, 2)
            assert (raw.values_at(ends) == FREE).all(), name
            cells = grid.world_to_cell(ends)
            assert (_clearance_to_unfree(grid)[cells[:, 1], cells[:, 0]] > clearance).all(), name
            assert (np.hypot(*(pairs[:, 1, :2] - pairs[:, 0, :2]).T) >= separation).all(), name


def test_sampled_pairs_are_seeded_in_one_region_and_facing_the_goal():
    grid = building_grid()
    region = robot_region(grid, CLEARANCE_M)
    a = sample_pairs(grid, 5, CLEARANCE_M, 6.0, seed=3)
    np.testing.assert_array_equal(a, sample_pairs(grid, 5, CLEARANCE_M, 6.0, seed=3))
    assert not np.array_equal(a, sample_pairs(grid, 5, CLEARANCE_M, 6.0, seed=4))
    cells = grid.world_to_cell(a[:, :, :2].reshape(-1, 2))
    assert region[cells[:, 1], cells[:, 0]].all()
    d = a[:, 1, :2] - a[:, 0, :2]
    np.testing.assert_allclose(a[:, 0, 2], np.arctan2(d[:, 1], d[:, 0]))
    with pytest.raises(InputError, match=r"places\.min_separation_m"):
        sample_pairs(grid, 5, CLEARANCE_M, 50.0, seed=0)
    with pytest.raises(InputError, match="no cell of the map"):
        robot_region(grid, 5.0)


@pytest.mark.parametrize(
    ("point", "message"),
    [
        ((50.0, 1.0), "lies outside the map"),
        ((3.0, 6.0), "lies in unknown space"),
        ((0.95, 2.0), "lies in an occupied cell"),
        ((1.2, 2.0), "closer than the robot's clearance"),
        ((11.5, 5.8), "closer than the robot's clearance"),  # next to the frontier
    ],
)
def test_a_point_off_the_known_free_space_is_refused_by_name(point, message):
    with pytest.raises(InputError, match=message) as err:
        check_point(building_grid(), point, "start", CLEARANCE_M)
    assert "field 'start'" in str(err.value) and "\n" not in str(err.value)


def test_a_places_file_beside_the_map_gives_waypoints_routes_and_pairs(map_yaml):
    doc = {
        "waypoints": {"a": [3.0, 2.5], "b": [11.5, 4.0, 1.57]},
        "routes": {"across": ["a", "b"]},
        "pairs": [["a", "b"]],
    }
    places = places_path(map_yaml)
    assert places.name == "building.places.yaml"
    places.write_text(yaml.safe_dump(doc))
    world = resolve_world(map_yaml)
    assert world.routes == {"across": ("a", "b")} and world.pairs == (("a", "b"),)
    assert world.waypoints["b"].yaw == pytest.approx(1.57)
    doc["waypoints"]["b"] = [3.0, 7.0]
    places.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match="unknown space") as err:
        resolve_world(map_yaml)
    assert "building.places.yaml" in str(err.value) and "waypoints.b" in str(err.value)
    doc["waypoints"]["b"] = [11.5, 4.0]
    doc["routes"]["across"] = ["a", "c"]
    places.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match="unknown waypoint 'c'"):
        resolve_world(map_yaml)
