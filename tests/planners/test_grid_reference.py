"""planners.grid_reference: the A* lattice optimum on the OMPL planners' cost and validity."""

import numpy as np
import pytest
from helpers import box_world, open_world
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from planners import CostGrid, cost_ratio, grid_plan, plan
from planners.grid_reference import MOVES
from planners.objectives import BLOCKED, walk_segment
from worlds import OccupancyGrid
from worlds.errors import InputError

RES = 0.05


def lattice_optimum(cost_grid, start_cell, goal_cell, moves):
    """Reference: scipy's Dijkstra over every lattice edge, built move by move (cell units)."""
    h, w = cost_grid.shape
    rows, cols, weights = [], [], []
    for dx, dy in moves:
        for iy in range(h):
            for ix in range(w):
                jx, jy = ix + dx, iy + dy
                if not (0 <= jx < w and 0 <= jy < h) or cost_grid.blocked[iy, ix]:
                    continue
                centres = (ix + 0.5, iy + 0.5, jx + 0.5, jy + 0.5)
                c = walk_segment(cost_grid.values, cost_grid.blocked, *centres, True)
                if c != BLOCKED:
                    rows.append(iy * w + ix)
                    cols.append(jy * w + jx)
                    weights.append(c)
    graph = coo_matrix((weights, (rows, cols)), shape=(h * w, h * w)).tocsr()
    dist = dijkstra(graph, indices=start_cell[1] * w + start_cell[0])
    return dist[goal_cell[1] * w + goal_cell[0]] * cost_grid.resolution_m


@pytest.mark.parametrize("connectivity", [8, 16])
def test_astar_finds_the_lattice_optimum(connectivity):
    # A small room with a box in it and a random risk layer.
    world = box_world()
    grid = OccupancyGrid.from_world(world, 0.25)
    rng = np.random.default_rng(2)
    risk = rng.random(grid.shape)
    start, goal = np.array([1.1, 4.1]), np.array([8.9, 2.6])
    result = grid_plan(
        grid, start, goal, risk, weight=2.0, robot_radius_m=0.2, connectivity=connectivity
    )
    cg = CostGrid.build(grid, risk, 2.0, 0.2)
    cells = cg.cell_of(cg.to_grid(np.stack([start, goal])))
    optimum = lattice_optimum(cg, cells[0], cells[1], MOVES[connectivity])
    path = cg.to_grid(result.waypoints_xy)
    # The path's lattice part (between the two cell centres) costs the optimum exactly.
    assert cg.segment_costs(path[1:-1]).sum() == pytest.approx(optimum, rel=1e-9)
    assert cg.path_free(path)
    assert result.objective == pytest.approx(cg.path_stats(path)[2])


def test_more_moves_get_closer_to_the_straight_line():
    grid = OccupancyGrid.from_world(open_world(30.0, 10.0), RES)
    start, goal = (1.0, 1.0), (29.0, 9.3)  # an angle no lattice move has
    straight = np.hypot(28.0, 8.3)
    eight = grid_plan(grid, start, goal, connectivity=8)
    sixteen = grid_plan(grid, start, goal, connectivity=16)
    assert straight <= sixteen.length_m <= eight.length_m
    # Worst-case excess of the lattices over a straight line, 1 / cos(half the largest angle
    # between neighbouring moves): 8.2 % (45 deg) and 2.7 % (26.6 deg); plus the hops
    # between the end points and their cell centres (half a cell diagonal each, before and
    # after the lattice excess).
    slack = 2.1 * np.sqrt(2.0) * RES
    assert eight.length_m <= 1.083 * straight + slack
    assert sixteen.length_m <= 1.028 * straight + slack


def test_axis_aligned_path_is_exact():
    grid = OccupancyGrid.from_world(open_world(30.0, 10.0), RES)
    result = grid_plan(grid, (1.025, 5.025), (28.025, 5.025))  # on cell centres
    assert result.length_m == pytest.approx(27.0)
    assert result.cost_integral == 0.0 and result.solved


def test_grid_reference_is_a_lower_bound_for_ompl_up_to_the_lattice_excess():
    world = box_world()
    grid = OccupancyGrid.from_world(world, RES)
    c = grid.cell_centers()
    risk = 0.5 * (1.0 + np.sin(c[..., 0]) * np.cos(c[..., 1]))
    start, goal = world.poses(["start", "goal"])
    reference = grid_plan(grid, start, goal, risk, weight=2.0)
    result = plan(grid, start, goal, risk, weight=2.0, planner="bit_star")
    ratio = cost_ratio(result, reference)
    # A 16-connected lattice path costs at most ~2.7 % more than the continuous optimum.
    assert 1.0 / 1.03 <= ratio <= 1.10


def test_bad_connectivity():
    grid = OccupancyGrid.from_world(box_world(), RES)
    with pytest.raises(InputError) as err:
        grid_plan(grid, (1.0, 4.0), (9.0, 4.0), connectivity=4)
    assert err.value.field == "connectivity"
