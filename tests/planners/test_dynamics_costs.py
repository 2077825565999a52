"""Dynamics costs in the planners: the upstream cost is 0 with a unit flow and 2 against it per
metre; OMPL and the grid A* go around a busy band when the weight is on (and through it when
off) and move into the lane that flows their way; weight 0 plans what no layer plans."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import open_world

from planners import CostGrid, grid_plan, plan
from planners.integrals import segment_cost
from worlds import OccupancyGrid
from worlds.errors import InputError

RES = 0.25


@pytest.fixture(scope="module")
def grid():
    return OccupancyGrid.from_world(open_world(10.0, 6.0), RES)


def unit_flow(shape, heading):
    """Upstream layers of one component of weight 1 at ``heading`` in every cell."""
    return np.stack(
        [np.ones(shape), np.full(shape, np.cos(heading)), np.full(shape, np.sin(heading))]
    )


def band(grid):
    """Intensity cost 1 on x in [4, 6] m for y below 4.5 m, 0 elsewhere (a busy cross aisle)."""
    h, w = grid.shape
    iy, ix = np.mgrid[0:h, 0:w]
    x, y = (ix + 0.5) * RES + grid.origin[0], (iy + 0.5) * RES + grid.origin[1]
    return ((x >= 4.0) & (x <= 6.0) & (y <= 4.5)).astype(float)


@pytest.mark.parametrize(
    ("points", "expected"),
    [
        ([[1.0, 3.0], [4.0, 3.0]], 0.0),  # with the flow: free
        ([[4.0, 3.0], [1.0, 3.0]], 6.0),  # against it: 2 per metre
        ([[2.0, 1.0], [2.0, 4.0]], 3.0),  # across it: 1 per metre
    ],
)
def test_upstream_cost_of_a_unit_flow(grid, points, expected):
    cg = CostGrid.build(
        grid,
        None,
        0.0,
        0.0,
        dynamics=unit_flow(grid.shape, 0.0),
        dynamics_weight=1.0,
        dynamics_cost="upstream",
    )
    p = cg.to_grid(np.array(points))
    assert cg.dynamics_integral(p) == pytest.approx(expected, abs=1e-9)
    length, _, objective = cg.path_stats(p)
    assert objective == pytest.approx(length + expected, abs=1e-9)


def test_segment_cost_kernel_in_cells():
    values = np.ones((4, 4))
    blocked = np.zeros((4, 4), bool)
    flow = unit_flow((4, 4), np.pi / 2)  # flowing north
    north = segment_cost(values, flow, True, blocked, 0.5, 0.5, 0.5, 3.5, False)
    south = segment_cost(values, flow, True, blocked, 0.5, 3.5, 0.5, 0.5, False)
    assert north == pytest.approx(3.0) and south == pytest.approx(3.0 + 6.0)
    assert segment_cost(values, flow, False, blocked, 0.5, 3.5, 0.5, 0.5, False) == 3.0


@pytest.mark.parametrize("planner", ["ompl", "grid"])
def test_planner_goes_around_a_busy_band_only_when_the_weight_is_on(grid, planner):
    start, goal = (1.0, 2.0), (9.0, 2.0)
    layer = band(grid)

    def run(weight):
        kwargs = dict(dynamics=layer, dynamics_weight=weight, robot_radius_m=0.2)
        if planner == "grid":
            return grid_plan(grid, start, goal, None, **kwargs)
        return plan(grid, start, goal, None, seed=1, time_limit_s=300.0, **kwargs)

    off, on = run(0.0), run(5.0)
    assert off.length_m == pytest.approx(8.0, rel=0.05)
    assert off.dynamics_integral == pytest.approx(2.0, rel=0.05)  # 2 m through the band
    assert on.dynamics_integral < 0.05
    assert on.length_m > off.length_m + 1.0
    assert on.objective == pytest.approx(on.length_m + 5.0 * on.dynamics_integral)


@pytest.mark.parametrize("planner", ["bit_star", "fmt_star", "grid"])
def test_planner_moves_into_the_lane_that_flows_its_way(grid, planner):
    # The south half flows east, the north half west; the robot goes west along y = 1.5.
    h, w = grid.shape
    iy = np.mgrid[0:h, 0:w][0]
    north = ((iy + 0.5) * RES + grid.origin[1]) > 3.0
    flow = np.where(north, unit_flow(grid.shape, np.pi), unit_flow(grid.shape, 0.0))
    start, goal = (9.0, 1.5), (1.0, 1.5)
    kwargs = dict(dynamics=flow, dynamics_cost="upstream", robot_radius_m=0.2)
    if planner == "grid":
        result = grid_plan(grid, start, goal, None, dynamics_weight=1.0, **kwargs)
    else:
        result = plan(grid, start, goal, None, dynamics_weight=1.0, seed=2, planner=planner,
                      time_limit_s=300.0, **kwargs)  # fmt: skip
    along = result.waypoints_xy[1:-1]
    assert (along[:, 1] > 3.0).any()
    # Mostly with the flow: far less than going 8 m straight against it (16).
    assert result.dynamics_integral < 6.0


def test_weight_zero_plans_exactly_what_no_layer_plans(grid):
    start, goal = (1.0, 2.0), (9.0, 2.5)
    risk = np.random.default_rng(0).random(grid.shape)
    # A budget, not the clock, ends both searches (so a loaded machine plans the same).
    budget = dict(weight=2.0, seed=3, max_iterations=400, time_limit_s=300.0)
    plain = plan(grid, start, goal, risk, **budget)
    with_layer = plan(grid, start, goal, risk, dynamics=band(grid), **budget)
    np.testing.assert_array_equal(plain.waypoints_xy, with_layer.waypoints_xy)
    assert plain.objective == with_layer.objective


ONES = np.ones((24, 40))
BAD_DYNAMICS = [
    (dict(dynamics_weight=-1.0), "dynamics_weight"),
    (dict(dynamics_cost="downstream"), "dynamics_cost"),
    (dict(dynamics=np.ones((2, 2)), dynamics_weight=1.0), "dynamics"),
    (dict(dynamics=-ONES, dynamics_weight=1.0), "dynamics"),
    # m < hypot(a, b): a negative mixture weight somewhere.
    (dict(dynamics=np.stack([0 * ONES, ONES, 0 * ONES]), dynamics_cost="upstream"), "dynamics"),
]


@pytest.mark.parametrize(("kwargs", "field"), BAD_DYNAMICS)
def test_bad_dynamics_inputs_name_the_field(grid, kwargs, field):
    assert grid.shape == ONES.shape
    with pytest.raises(InputError) as err:
        CostGrid.build(grid, None, 0.0, 0.2, **kwargs)
    assert err.value.field == field


@pytest.mark.parametrize("planner", ["rrt_star", "informed_rrt_star"])
def test_planners_that_reverse_costs_refuse_the_upstream_cost(grid, planner):
    flow = unit_flow(grid.shape, 0.0)
    with pytest.raises(InputError, match="reverse") as err:
        plan(
            grid,
            (1, 1),
            (9, 1),
            None,
            dynamics=flow,
            dynamics_weight=1.0,
            dynamics_cost="upstream",
            planner=planner,
        )
    assert err.value.field == "planner"
