"""What a process's runs share: a map of dynamics in the spec moves the risk-aware path."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers import combine_lanes, room_walls, walker_lane

from quality.dynamics.files import save_npz
from quality.dynamics.mod import build_map
from testbed.experiments import cache
from testbed.experiments.spec import PlannerSpec
from worlds import LidarSpec
from worlds.errors import InputError
from worlds.world import World


@pytest.fixture(scope="module")
def world_and_map(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dyn")
    room = World(name="room", bounds=(0.0, 0.0, 12.0, 10.0), obstacles=room_walls(12.0, 10.0))
    world_file = room.save(folder / "room.yaml")
    rng = np.random.default_rng(0)
    # A busy cross aisle: people walking north on x in [5, 7] from y = 0 to 6 m.
    lanes = [
        walker_lane((x, 0.0), np.pi / 2, 1.2, 30, 6.0, 100 * i, rng)
        for i, x in enumerate((5.5, 6.0, 6.5))
    ]
    t, ids, xy = combine_lanes(*lanes)
    mod = build_map(t, ids, xy, resolution_m=1.0, extent_xy=(0.0, 0.0, 12.0, 10.0))
    return str(world_file), save_npz(folder / "aisle.npz", mod), folder


def _path(world_file, planner, weight, folder):
    result = cache.plan_path(
        world_file,
        0.2,
        LidarSpec(max_range_m=4.0),
        "alpha_nobili",
        folder,
        np.array([1.0, 3.0, 0.0]),
        np.array([11.0, 3.0, 0.0]),
        weight,
        planner,
        0.3,
    )
    return result.waypoints_xy


def test_the_risk_aware_path_goes_around_a_busy_aisle_and_the_shortest_does_not(world_and_map):
    world_file, mod_file, folder = world_and_map
    off = PlannerSpec(name="bit_star")
    on = dataclasses.replace(off, dynamics_map=str(mod_file), dynamics_weight=20.0)
    assert _path(world_file, off, 1.0, folder)[:, 1].max() < 4.0  # straight through
    assert _path(world_file, on, 1.0, folder)[:, 1].max() > 6.0  # above the aisle's end
    np.testing.assert_array_equal(  # weight 0: a shortest path, the map changes nothing
        _path(world_file, on, 0.0, folder), _path(world_file, off, 0.0, folder)
    )


def test_a_missing_map_of_dynamics_names_the_field(world_and_map, tmp_path):
    world_file, _, folder = world_and_map
    planner = PlannerSpec(dynamics_map=str(tmp_path / "none.npz"), dynamics_weight=1.0)
    with pytest.raises(InputError) as err:
        _path(world_file, planner, 1.0, folder)
    assert err.value.field == "dynamics_map"
