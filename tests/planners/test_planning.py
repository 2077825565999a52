"""planners.objectives and planners.planning: exact cost integrals, validity, OMPL plans."""

import itertools

import numpy as np
import pytest
from helpers import box_world, disc_clearance, open_world, room_walls

from planners import PLANNERS, ROBOT_RADIUS_M, CostGrid, grid_plan, open_space_risk, plan
from planners.objectives import BLOCKED, walk_segment
from planners.planning import refine_path
from worlds import UNKNOWN, Box, OccupancyGrid, World
from worlds.catalog import resolve_world
from worlds.errors import InputError

RES = 0.05
RADIUS = 0.3
# Spacing of the dense collision check along a path (m).
DENSE_STEP_M = 0.01
# A box edge may lie up to one cell beyond its outermost occupied cell centre, and a
# point up to half a cell diagonal from its own centre: the rasterised clearance can
# overstate the true one by this much (m).
RASTER_SLACK_M = 1.5 * np.sqrt(2.0) * RES


@pytest.fixture(scope="module")
def box_grid():
    return OccupancyGrid.from_world(box_world(), RES)


def dense(points, step=DENSE_STEP_M):
    """Points every ``step`` metres along a ``(K, 2)`` polyline, vertices included."""
    out = [points[:1]]
    for a, b in itertools.pairwise(points):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step)))
        out.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.vstack(out)


def aisle_risk(grid, world, margin_m=2.0):
    """Risk 1 over the middle of the shelf block (feature-poor aisles), 0 elsewhere."""
    shelves = np.array([b.as_row() for b in world.obstacles if b.kind == "shelf"])
    x0 = (shelves[:, 0] - shelves[:, 3] / 2).min() + margin_m
    x1 = (shelves[:, 0] + shelves[:, 3] / 2).max() - margin_m
    y0 = (shelves[:, 1] - shelves[:, 4] / 2).min()
    y1 = (shelves[:, 1] + shelves[:, 4] / 2).max()
    c = grid.cell_centers()
    inside = (c[..., 0] > x0) & (c[..., 0] < x1) & (c[..., 1] > y0) & (c[..., 1] < y1)
    return inside.astype(float)


def wavy_risk(grid):
    """A smooth risk field in [0, 1]: no path avoids it, every optimum trades length for it."""
    c = grid.cell_centers()
    return 0.5 * (1.0 + np.sin(c[..., 0] / 2.0) * np.cos(c[..., 1] / 1.5))


# --- exact line integrals ------------------------------------------------------------


def test_walk_segment_matches_dense_sampling():
    rng = np.random.default_rng(0)
    values = rng.random((20, 30))
    free = np.zeros((20, 30), bool)
    for _ in range(50):
        x0, x1 = rng.uniform(0, 30, 2)
        y0, y1 = rng.uniform(0, 20, 2)
        t = (np.arange(100_000) + 0.5) / 100_000
        xs, ys = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
        ref = values[ys.astype(int), xs.astype(int)].mean() * np.hypot(x1 - x0, y1 - y0)
        got = walk_segment(values, free, x0, y0, x1, y1, False)
        assert got == pytest.approx(ref, abs=1e-3 * max(1.0, ref))


def test_walk_segment_known_stencils_symmetry_and_additivity():
    rng = np.random.default_rng(1)
    v = rng.random((6, 6))
    free = np.zeros((6, 6), bool)
    # Centre to centre: straight, diagonal (through a corner) and a knight's move.
    assert walk_segment(v, free, 0.5, 0.5, 1.5, 0.5, False) == pytest.approx(
        0.5 * (v[0, 0] + v[0, 1])
    )
    assert walk_segment(v, free, 0.5, 0.5, 1.5, 1.5, False) == pytest.approx(
        np.sqrt(2) / 2 * (v[0, 0] + v[1, 1])
    )
    assert walk_segment(v, free, 0.5, 0.5, 2.5, 1.5, False) == pytest.approx(
        np.sqrt(5) / 4 * (v[0, 0] + v[0, 1] + v[1, 1] + v[1, 2])
    )
    a, b, m = (0.3, 4.9), (5.7, 0.2), (2.0, 3.42)
    whole = walk_segment(v, free, *a, *b, False)
    assert walk_segment(v, free, *b, *a, False) == pytest.approx(whole)
    t = (m[0] - a[0]) / (b[0] - a[0])
    mid = (m[0], a[1] + t * (b[1] - a[1]))
    parts = walk_segment(v, free, *a, *mid, False) + walk_segment(v, free, *mid, *b, False)
    assert parts == pytest.approx(whole)
    ones = np.ones((6, 6))
    assert walk_segment(ones, free, *a, *b, False) == pytest.approx(np.hypot(5.4, 4.7))


def test_walk_segment_blocking_and_corners():
    v = np.ones((4, 4))
    blocked = np.zeros((4, 4), bool)
    blocked[0, 1] = True  # beside the corner (1, 1) that the diagonal passes through
    assert walk_segment(v, blocked, 0.5, 0.5, 1.5, 1.5, True) == BLOCKED
    assert walk_segment(v, blocked, 0.5, 0.5, 0.5, 3.5, True) == pytest.approx(3.0)
    assert walk_segment(v, blocked, 0.5, 0.5, 3.5, 0.5, True) == BLOCKED


# --- the problem's grid and its checks --------------------------------------------


def test_cost_grid_inflates_by_the_radius(box_grid):
    cg = CostGrid.build(box_grid, None, 0.0, RADIUS)
    centres = box_grid.cell_centers()
    clearance = disc_clearance(box_world(), centres.reshape(-1, 2), 0.0).reshape(box_grid.shape)
    assert not cg.blocked[clearance > RADIUS + RASTER_SLACK_M].any()
    assert cg.blocked[clearance < RADIUS - RASTER_SLACK_M].all()
    assert np.all(cg.values == 1.0)


def _with_cell(shape, value):
    cost = np.zeros(shape)
    cost[5, 5] = value
    return cost


@pytest.mark.parametrize(
    ("make_cost", "text"),
    [
        (lambda shape: np.zeros((3, 3)), "shape"),
        (lambda shape: _with_cell(shape, np.nan), "NaN"),
        (lambda shape: _with_cell(shape, np.inf), "NaN or infinite"),
        (lambda shape: _with_cell(shape, -0.1), "negative"),
    ],
)
def test_bad_cost_layers(box_grid, make_cost, text):
    cost = make_cost(box_grid.shape)
    for planner in (plan, grid_plan):
        with pytest.raises(InputError, match=text) as err:
            planner(box_grid, (1.0, 4.0), (9.0, 4.0), cost)
        assert err.value.field == "cost"


def test_bad_arguments(box_grid):
    s, g = (1.0, 4.0), (9.0, 4.0)
    cost = np.zeros(box_grid.shape)
    cases = [
        ({"planner": "prm_star"}, "planner"),
        ({"weight": -1.0}, "weight"),
        ({"weight": np.nan}, "weight"),
        ({"robot_radius_m": -0.1}, "robot_radius_m"),
        ({"time_limit_s": 0.0}, "time_limit_s"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"seed": -1}, "seed"),
    ]
    for kwargs, field in cases:
        with pytest.raises(InputError) as err:
            plan(box_grid, s, g, cost, **kwargs)
        assert err.value.field == field, kwargs
    with pytest.raises(InputError, match="use one of rrt_star"):
        plan(box_grid, s, g, planner="nope")


def test_bad_start_and_goal(box_grid):
    ok = (1.0, 4.0)
    for start, goal, field, text in [
        ((-1.0, 4.0), ok, "start", "outside the map"),
        (ok, (9.0, 40.0), "goal", "outside the map"),
        ((3.0, 2.0), ok, "start", "in collision"),  # inside the shelf at (3, 2)
        (ok, (9.8 - 0.1, 4.0), "goal", "in collision"),  # closer than the radius to a wall
        ((np.nan, 4.0), ok, "start", "finite"),
    ]:
        with pytest.raises(InputError, match=text) as err:
            plan(box_grid, start, goal)
        assert err.value.field == field
        with pytest.raises(InputError, match=text):
            grid_plan(box_grid, start, goal)


def test_unreachable_goal():
    # A wall across the room with a gap narrower than the robot's diameter.
    gap = 0.4
    world = World(
        "split",
        (0.0, 0.0, 10.0, 6.0),
        obstacles=(
            *room_walls(10.0, 6.0),
            Box(5.0, (6.0 - gap) / 4, 0.0, 0.2, (6.0 - gap) / 2),
            Box(5.0, 6.0 - (6.0 - gap) / 4, 0.0, 0.2, (6.0 - gap) / 2),
        ),
    )
    grid = OccupancyGrid.from_world(world, RES)
    with pytest.raises(InputError, match="cannot be reached") as err:
        plan(grid, (2.0, 3.0), (8.0, 3.0), robot_radius_m=RADIUS)
    assert err.value.field == "goal"
    result = plan(grid, (2.0, 3.0), (8.0, 3.0), robot_radius_m=0.1, max_iterations=300)  # fits
    assert result.solved


# --- plans ---------------------------------------------------------------------------


@pytest.mark.parametrize("planner", list(PLANNERS))
def test_every_planner_plans_collision_free(box_grid, planner):
    world = box_world()
    start, goal = world.poses(["start", "goal"])
    risk = np.zeros(box_grid.shape)
    risk[:, : box_grid.shape[1] // 2] = 0.5
    result = plan(box_grid, start, goal, risk, planner=planner, robot_radius_m=RADIUS)
    assert result.solved and result.planner == planner
    path = result.waypoints_xy
    np.testing.assert_allclose(path[0], start[:2], atol=1e-9)
    np.testing.assert_allclose(path[-1], goal[:2], atol=1e-9)
    points = dense(path)
    cg = CostGrid.build(box_grid, risk, result.weight, RADIUS)
    ix, iy = cg.cell_of(cg.to_grid(points)).T
    assert not cg.blocked[iy, ix].any()
    assert disc_clearance(world, points, RADIUS).min() > -RASTER_SLACK_M
    straight = np.hypot(*(goal[:2] - start[:2]))
    assert result.length_m >= straight - 1e-9
    assert result.objective == pytest.approx(result.length_m + result.weight * result.cost_integral)


def test_risk_aware_path_trades_length_for_risk():
    world = resolve_world("warehouse")
    grid = OccupancyGrid.from_world(world, RES)
    risk = aisle_risk(grid, world)
    start, goal = world.poses(["aisle_2_w", "aisle_2_e"])
    shortest = plan(grid, start, goal, risk, weight=0.0)
    aware = plan(grid, start, goal, risk, weight=4.0)
    assert shortest.objective == pytest.approx(shortest.length_m)
    assert shortest.cost_integral > 10.0  # straight down the feature-poor aisle
    assert aware.cost_integral < 0.1 * shortest.cost_integral
    assert aware.length_m > shortest.length_m
    weighted = shortest.length_m + 4.0 * shortest.cost_integral
    assert aware.objective < weighted


def test_same_seed_same_plan_other_seed_other_plan():
    world = resolve_world("corridor")
    grid = OccupancyGrid.from_world(world, RES)
    risk = wavy_risk(grid)
    start, goal = world.poses(["corridor_1_w", "corridor_1_e"])
    kwargs = {"planner": "rrt_star", "max_iterations": 400, "time_limit_s": 60.0}
    a = plan(grid, start, goal, risk, seed=3, **kwargs)
    b = plan(grid, start, goal, risk, seed=3, **kwargs)
    c = plan(grid, start, goal, risk, seed=4, **kwargs)
    assert a.iterations == b.iterations == 400
    np.testing.assert_array_equal(a.waypoints_xy, b.waypoints_xy)
    assert a.objective == b.objective
    assert a.waypoints_xy.shape != c.waypoints_xy.shape or not np.array_equal(
        a.waypoints_xy, c.waypoints_xy
    )


def test_straight_line_when_nothing_is_in_the_way():
    grid = OccupancyGrid.from_world(open_world(30.0, 10.0), RES)
    result = plan(grid, (1.0, 2.0), (29.0, 8.0), planner="rrt_star", max_iterations=300)
    assert result.length_m == pytest.approx(np.hypot(28.0, 6.0), rel=1e-9)
    assert len(result.waypoints_xy) == 2


@pytest.mark.parametrize("planner", list(PLANNERS))
def test_start_at_the_goal(box_grid, planner):
    result = plan(box_grid, (1.0, 4.0, 0.3), (1.0, 4.0, -2.0), planner=planner)
    assert result.solved and result.length_m == 0.0
    np.testing.assert_array_equal(result.waypoints_xy, [[1.0, 4.0], [1.0, 4.0]])


def test_too_small_a_budget_is_reported_not_raised(box_grid):
    result = plan(box_grid, (1.0, 4.0), (9.0, 4.0), planner="rrt_star", max_iterations=1)
    assert result.status in ("approximate", "failed") and not result.solved


def test_refinement_never_raises_the_objective(box_grid):
    world = box_world()
    risk = wavy_risk(box_grid)
    cg = CostGrid.build(box_grid, risk, 3.0, RADIUS)
    start, goal = world.poses(["start", "goal"])
    reference = grid_plan(box_grid, start, goal, risk, weight=3.0, robot_radius_m=RADIUS)
    path = cg.to_grid(reference.waypoints_xy)
    shorter = refine_path(cg, path)
    assert cg.path_free(shorter)
    assert cg.path_stats(shorter)[2] <= cg.path_stats(path)[2] + 1e-9
    np.testing.assert_allclose(shorter[[0, -1]], path[[0, -1]])
    assert len(shorter) < len(path)


@pytest.mark.parametrize(
    ("world_name", "pair", "risk_of"),
    [
        ("warehouse", ("aisle_3_w", "aisle_3_e"), "aisles"),
        ("corridor", ("corridor_1_w", "corridor_1_e"), "open-space"),
    ],
)
def test_risk_aware_plan_within_ten_percent_of_grid_optimum_at_the_default_budget(
    world_name, pair, risk_of
):
    # The iteration budget, not the clock, ends the search (the 30 s cap is never reached
    # on the shipped worlds), so the result does not depend on the machine's speed.
    world = resolve_world(world_name)
    grid = OccupancyGrid.from_world(world, RES)
    risk = aisle_risk(grid, world) if risk_of == "aisles" else open_space_risk(grid)
    start, goal = world.poses(list(pair))
    reference = grid_plan(grid, start, goal, risk)
    result = plan(grid, start, goal, risk, time_limit_s=30.0)
    assert result.solved
    assert result.objective <= 1.10 * reference.objective
    points = dense(result.waypoints_xy)
    cg = CostGrid.build(grid, risk, result.weight, ROBOT_RADIUS_M)
    ix, iy = cg.cell_of(cg.to_grid(points)).T
    assert not cg.blocked[iy, ix].any()
    assert disc_clearance(world, points, ROBOT_RADIUS_M).min() > -RASTER_SLACK_M


def test_the_time_limit_stops_the_search(box_grid):
    limit = 0.2
    result = plan(
        box_grid,
        (1.0, 4.0),
        (9.0, 4.0),
        planner="rrt_star",
        time_limit_s=limit,
        max_iterations=10**9,
    )
    assert result.solved and result.iterations < 10**9
    assert limit <= result.planning_time_s < limit + 2.0


def test_unknown_space_is_invalid_and_kept_at_the_clearance_unless_allowed():
    cells = np.zeros((20, 60), np.int8)
    cells[:, 28:32] = UNKNOWN  # a band of unknown space splits the map
    grid = OccupancyGrid(cells, 0.1)
    with pytest.raises(InputError, match="cannot be reached"):
        plan(grid, (1.0, 1.0), (5.0, 1.0), robot_radius_m=0.3)
    # 0.2 m from the band: fine for an obstacle-free cell, too close to unknown space.
    with pytest.raises(InputError, match="in collision"):
        plan(grid, (2.6, 1.0), (1.0, 1.0), robot_radius_m=0.3)
    crossing = plan(grid, (1.0, 1.0), (5.0, 1.0), robot_radius_m=0.3, allow_unknown=True)
    assert crossing.solved
    assert crossing.length_m == pytest.approx(4.0, rel=0.02)
