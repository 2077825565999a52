"""Planning figure: the plans of a query over the map and the risk layer."""

from helpers import box_world

from planners import grid_plan, open_space_risk
from testbed.figures.plans import plot_plans
from worlds import OccupancyGrid


def test_plot_plans_writes_a_png_with_and_without_a_risk_layer(tmp_path):
    world = box_world()
    grid = OccupancyGrid.from_world(world, 0.1)
    s, g = world.poses(list(world.pairs[0]))
    risk = open_space_risk(grid)
    plans = {"grid optimum": grid_plan(grid, s, g, risk)}
    assert plot_plans(world, grid, risk, plans, tmp_path / "a.png").stat().st_size > 0
    assert plot_plans(world, grid, None, plans, tmp_path / "b.png").stat().st_size > 0
