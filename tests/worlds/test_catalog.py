"""Resolving what a user types: a grid from a ROS map YAML, a bare image or a world spec."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import box_world

from worlds.catalog import IMAGE_THRESHOLDS, resolve_grid
from worlds.grid import OccupancyGrid


@pytest.fixture(scope="module")
def room() -> OccupancyGrid:
    """The box world at 0.1 m."""
    return OccupancyGrid.from_world(box_world(), 0.1)


@pytest.fixture(scope="module")
def map_yaml(room, tmp_path_factory):
    return room.save(tmp_path_factory.mktemp("maps") / "room.yaml")


def test_resolve_grid_reads_map_yamls_images_and_worlds(room, map_yaml):
    name, grid = resolve_grid(str(map_yaml), 0.05, 0.196, 0.65)
    assert name == "room" and grid == room
    image = map_yaml.with_suffix(".pgm")
    name, grid = resolve_grid(str(image), 0.1, 0.196, 0.65)
    assert name == "room"
    np.testing.assert_array_equal(grid.cells, room.cells)
    np.testing.assert_array_equal(resolve_grid(str(image), 0.1)[1].cells, room.cells)
    name, grid = resolve_grid("corridor", 0.1, 0.196, 0.65)
    assert name == "corridor" and grid.resolution_m == 0.1
    _, solid = resolve_grid("corridor", 0.1, solid_worlds=True)
    assert not solid.unknown.any()
    # Scanned: the surfaces stay, the interiors of the thick blocks are unknown.
    assert grid.unknown.any() and (grid.unknown <= solid.occupied).all()
    np.testing.assert_array_equal(grid.free, solid.free)


def test_resolve_grid_reads_intel_with_the_data_readme_thresholds(shared_data):
    path = shared_data / "maps/ipa_coverage_planning/intel_map.png"
    assert IMAGE_THRESHOLDS[path.name] == (0.02, 0.155)
    _, grid = resolve_grid(str(path), 0.05)
    # The data README's class fractions for these thresholds: 0.56 / 0.08 / 0.36.
    assert grid.free.mean() == pytest.approx(0.56, abs=0.01)
    assert grid.occupied.mean() == pytest.approx(0.08, abs=0.01)
    assert grid.unknown.mean() == pytest.approx(0.36, abs=0.01)
    _, ros = resolve_grid(str(path), 0.05, 0.196, 0.65)
    assert ros.occupied.mean() < 0.5 * grid.occupied.mean()
