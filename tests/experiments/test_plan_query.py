"""One planning query: the three plans, the cost layer a name gives, the query's poses."""

import numpy as np
import pytest
from helpers import box_world

from planners import open_space_risk
from testbed.experiments.plan_query import (
    GRID_OPTIMUM,
    RISK_AWARE,
    SHORTEST,
    cost_layer,
    plan_query,
    query_poses,
)
from worlds import OccupancyGrid
from worlds.errors import InputError


@pytest.fixture(scope="module")
def world():
    return box_world()


def test_cost_layer_names(world, tmp_path):
    grid = OccupancyGrid.from_world(world, 0.1)
    assert cost_layer("none", grid) is None
    np.testing.assert_array_equal(cost_layer("open-space", grid), open_space_risk(grid))
    layer = np.full(grid.shape, 0.25)
    np.save(tmp_path / "risk.npy", layer)
    np.testing.assert_array_equal(cost_layer(str(tmp_path / "risk.npy"), grid), layer)
    with pytest.raises(InputError, match="no cost layer"):
        cost_layer(str(tmp_path / "missing.npy"), grid)


def test_query_poses_from_a_pair_or_points(world):
    a, b = world.pairs[0]
    s, g, label = query_poses(world, 0)
    np.testing.assert_array_equal(np.stack([s, g]), world.poses([a, b]))
    assert label == f"{a}-{b}"
    start, goal = np.array([1.0, 1.0]), np.array([2.0, 2.0])
    assert query_poses(world, 0, start, goal)[2] == "query"
    with pytest.raises(InputError, match="both"):
        query_poses(world, 0, start, None)
    with pytest.raises(InputError, match="does not exist"):
        query_poses(world, len(world.pairs))


def test_plan_query_plans_three_ways_and_draws_them(world, tmp_path):
    s, g, label = query_poses(world, 0)
    steps = []
    query = plan_query(
        world,
        s,
        g,
        label,
        resolution_m=0.1,
        time_limit_s=0.5,
        out=tmp_path / "plans.png",
        progress=lambda step, done, total: steps.append((step, done, total)),
    )
    assert list(query.plans) == [SHORTEST, RISK_AWARE, GRID_OPTIMUM]
    assert steps == [(SHORTEST, 0, 3), (RISK_AWARE, 1, 3), (GRID_OPTIMUM, 2, 3)]
    assert query.reference is query.plans[GRID_OPTIMUM] and query.reference.solved
    assert query.plans[SHORTEST].weight == 0.0
    assert query.figure == tmp_path / "plans.png" and query.figure.stat().st_size > 0
    # Within its budget OMPL gets no better than the exact optimum on the same lattice cost.
    risk_aware = query.plans[RISK_AWARE]
    assert risk_aware.solved and risk_aware.objective >= 0.9 * query.reference.objective
    shortest_only = plan_query(world, s, g, label, cost="none", resolution_m=0.1)
    assert list(shortest_only.plans) == [SHORTEST, GRID_OPTIMUM] and shortest_only.risk is None
    assert shortest_only.figure is None
