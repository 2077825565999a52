"""The occlusion layer cached on disk and exported as nav2 layers, like alignability's."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from helpers import combine_lanes, room_walls, walker_lane

from quality.alignability.layers import AlignabilityMap
from quality.alignability.nav2 import costs_from_values
from quality.dynamics.files import save_npz
from quality.dynamics.layers import occlusion_layer
from quality.dynamics.mod import build_map
from testbed.experiments import cache
from testbed.experiments.dynamics_layers import (
    COMBINED,
    OCCLUSION,
    load_or_build_occlusion,
    occlusion_map,
    save_occlusion_outputs,
)
from worlds import LidarSpec
from worlds.grid import OccupancyGrid, load_map_values
from worlds.world import World

LIDAR = LidarSpec(beams=90, max_range_m=6.0)


@pytest.fixture(scope="module")
def room():
    world = World(name="room", bounds=(0.0, 0.0, 12.0, 10.0), obstacles=room_walls(12.0, 10.0))
    grid = OccupancyGrid.from_world(world, 0.1)
    rng = np.random.default_rng(0)
    # A busy lane across the room at y = 5 m.
    lanes = [
        walker_lane((0.5, y), 0.0, 1.2, 40, 11.0, 100 * i, rng) for i, y in enumerate((4.8, 5.2))
    ]
    mod = build_map(*combine_lanes(*lanes), resolution_m=1.0, extent_xy=(0.0, 0.0, 12.0, 10.0))
    return world, grid, mod


def test_the_layers_are_the_occlusion_and_the_cost_of_the_scan_that_remains(room):
    _, grid, mod = room
    occ = occlusion_layer(grid, LIDAR, mod, 0.5)
    cost = np.full(occ.shape, 0.4)
    amap = occlusion_map(grid, LIDAR, mod, 0.5, cost)
    assert amap.names == (OCCLUSION, COMBINED)
    np.testing.assert_array_equal(amap.evaluated, np.isfinite(occ))
    np.testing.assert_array_equal(amap.layer(OCCLUSION)[amap.evaluated], occ[amap.evaluated])
    o = amap.layer(OCCLUSION)
    np.testing.assert_allclose(amap.layer(COMBINED), 1.0 - 0.6 * (1.0 - o))
    # On the lane the crowd hides more of the scan than in a corner of the room.
    assert amap.value_at(OCCLUSION, np.array([6.0, 5.0])) > 2 * amap.value_at(
        OCCLUSION, np.array([1.0, 1.0])
    )


def test_a_second_build_comes_from_the_cache_and_another_map_does_not(room, tmp_path):
    _, grid, mod = room
    first = load_or_build_occlusion(grid, LIDAR, mod, 0.5, cache_dir=tmp_path)
    again = load_or_build_occlusion(grid, LIDAR, mod, 0.5, cache_dir=tmp_path)
    assert not first.cache_hit and again.cache_hit and again.path == first.path
    np.testing.assert_array_equal(again.map.layer(OCCLUSION), first.map.layer(OCCLUSION))
    empty = build_map([0.0, 1.0], [0, 0], [[0.5, 0.5], [0.6, 0.5]], extent_xy=mod.extent_xy)
    other = load_or_build_occlusion(grid, LIDAR, empty, 0.5, cache_dir=tmp_path)
    assert not other.cache_hit and other.path != first.path


def test_the_export_serves_the_layers_to_nav2_and_reads_back(room, tmp_path):
    _, grid, mod = room
    amap = occlusion_map(grid, LIDAR, mod, 0.5, np.full((20, 24), 0.2))
    paths = save_occlusion_outputs(amap, grid, tmp_path / "out", "room")
    assert AlignabilityMap.load(paths["npz"]).names == (OCCLUSION, COMBINED)
    assert paths["figure"].name == "occlusion.png" and paths["figure"].stat().st_size > 0
    for name in (OCCLUSION, COMBINED):
        back = costs_from_values(load_map_values(paths[name]).values)
        want = amap.layer(name)
        assert np.isnan(back[~amap.evaluated]).all()
        assert np.abs(back[amap.evaluated] - want[amap.evaluated]).max() <= 0.5 / 99 + 1e-12
    params = yaml.safe_load(paths["nav2_params"].read_text())
    assert {"alignability_map_server_occlusion", "alignability_map_server_combined"} <= set(params)


def test_the_process_cache_combines_with_the_alignability_layer(room, tmp_path):
    world, _, mod = room
    world_file = str(world.save(tmp_path / "room.yaml"))
    mod_file = str(save_npz(tmp_path / "lane.npz", mod))
    amap = cache.occlusion(world_file, 0.1, LIDAR, "alpha_nobili", mod_file, tmp_path)
    assert cache.occlusion(world_file, 0.1, LIDAR, "alpha_nobili", mod_file, tmp_path) is amap
    assert list((tmp_path / "occlusion").glob("*.npz"))  # cached on disk too
    inside = amap.evaluated
    assert (amap.layer(COMBINED)[inside] >= amap.layer(OCCLUSION)[inside] - 1e-12).all()
