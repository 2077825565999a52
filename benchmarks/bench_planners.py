"""Risk-aware planning speed: OMPL planners against the exact grid reference, same process.

Per planner: the time its best cost first comes within 10 % of the grid optimum (OMPL
Benchmark runs, raw planners without the refinement) as a multiple of the grid A*'s own
time; the rate of Python ``motionCost`` calls dispatched from C++ against calling the numba
segment integral directly from Python; and what :func:`planners.plan` (with its cost-aware
refinement) returns per planner, against the optimum. The cost layer is the map-only stand-in
:func:`planners.open_space_risk`. Run with ``make bench``.
"""

import itertools
import tempfile

import numpy as np
from ompl import geometric as og
from rich.console import Console
from rich.table import Table
from timing import best_seconds

from planners import DEFAULT_WEIGHT, PLANNERS, ROBOT_RADIUS_M, grid_plan, open_space_risk, plan
from planners.benchmark import BenchmarkConfig, make_query, run_benchmark
from planners.objectives import CostGrid, walk_segment
from planners.planning import simple_setup
from worlds import OccupancyGrid
from worlds.catalog import resolve_world

QUERIES = (("warehouse", 0), ("warehouse", 6), ("corridor", 0))
RESOLUTION_M = 0.05
RUNS = 3
TIME_LIMIT_S = 2.0
KERNEL_CALLS = 200_000


def problems():
    """``(name, grid, risk, start, goal)`` per query."""
    out = []
    for world_name, index in QUERIES:
        world = resolve_world(world_name)
        grid = OccupancyGrid.from_world(world, RESOLUTION_M)
        a, b = world.pairs[index]
        start, goal = world.poses([a, b])
        out.append((f"{world_name}-{a}-{b}", grid, open_space_risk(grid), start, goal))
    return out


def motion_cost_rates(grid, risk, start, goal):
    """Calls per second of the segment integral: from a Python loop, and as OMPL's
    ``motionCost`` dispatched from C++ (``PathGeometric.cost``), over the same random walk
    of 0.5-5 m steps."""
    cost_grid = CostGrid.build(grid, risk, DEFAULT_WEIGHT, ROBOT_RADIUS_M)
    rng = np.random.default_rng(0)
    step = rng.normal(size=(KERNEL_CALLS, 2))
    step *= (rng.uniform(0.5, 5.0, KERNEL_CALLS) / np.hypot(*step.T))[:, None]
    extent = np.array(cost_grid.extent_m) - 1e-6
    # A random walk folded back into the map (reflection keeps the step lengths).
    walk = np.abs(np.cumsum(np.vstack([extent / 2, step]), axis=0)) % (2 * extent)
    walk = np.where(walk > extent, 2 * extent - walk, walk)
    cells = (walk / RESOLUTION_M).tolist()
    values, blocked = cost_grid.values, cost_grid.blocked

    def loop():
        for (x0, y0), (x1, y1) in itertools.pairwise(cells):
            walk_segment(values, blocked, x0, y0, x1, y1, False)

    direct = KERNEL_CALLS / best_seconds(loop, 3)
    endpoints = cost_grid.check_endpoints(start, goal)
    ss, objective = simple_setup(cost_grid, endpoints, PLANNERS["bit_star"])
    si = ss.getSpaceInformation()
    path = og.PathGeometric(si)
    state = si.allocState()
    for x, y in walk:
        state[0], state[1] = float(x), float(y)
        path.append(state)
    dispatched = KERNEL_CALLS / best_seconds(lambda: path.cost(objective), 3)
    return direct, dispatched


def main():
    console = Console(width=130)
    queries = problems()
    grid_rows = []
    for name, grid, risk, start, goal in queries:
        grid_plan(grid, start, goal, risk)  # compile (or load the cache) before timing
        for connectivity in (8, 16):
            result = grid_plan(grid, start, goal, risk, connectivity=connectivity)
            seconds = best_seconds(
                lambda g=grid, s=start, e=goal, r=risk, c=connectivity: grid_plan(
                    g, s, e, r, connectivity=c
                ),
                3,
            )
            grid_rows.append((name, connectivity, result, seconds))
    grid_time = {name: s for name, c, _, s in grid_rows if c == 16}

    table = Table(title="Grid reference (A*, exact line-integral edge costs)")
    for col in ("query", "moves", "objective", "length (m)", "expanded", "time (s)"):
        table.add_column(col, justify="left" if col == "query" else "right")
    for name, connectivity, r, seconds in grid_rows:
        table.add_row(
            name,
            str(connectivity),
            f"{r.objective:.2f}",
            f"{r.length_m:.2f}",
            str(r.iterations),
            f"{seconds:.3f}",
        )
    console.print(table)

    config = BenchmarkConfig(runs=RUNS, time_limit_s=TIME_LIMIT_S)
    summaries = []
    with tempfile.TemporaryDirectory() as out:
        for name, grid, risk, start, goal in queries:
            report = run_benchmark(grid, [make_query(name, start, goal)], risk, config, out)
            summaries.extend(report.summaries)
    table = Table(
        title=f"OMPL Benchmark: time to within 10 % of the grid optimum ({RUNS} runs x "
        f"{TIME_LIMIT_S:g} s, raw planners)"
    )
    for col in (
        "query",
        "planner",
        "solved",
        "within 10 %",
        "time to 10 % (s)",
        "x grid A* time",
        f"cost / optimum at {TIME_LIMIT_S:g} s",
    ):
        table.add_column(col, justify="left" if col in ("query", "planner") else "right")
    for s in summaries:
        reach = s.time_to_reach_s
        table.add_row(
            s.experiment,
            s.planner,
            f"{s.solved}/{s.runs}",
            f"{s.reached}/{s.runs}",
            f"{reach:.2f}" if np.isfinite(reach) else "never",
            f"{reach / grid_time[s.experiment]:.0f}x" if np.isfinite(reach) else "-",
            f"{s.ratio_mean:.3f}",
        )
    console.print(table)

    _, grid, risk, start, goal = queries[0]
    direct, dispatched = motion_cost_rates(grid, risk, start, goal)
    table = Table(title=f"The segment integral, {KERNEL_CALLS} random 0.5-5 m segments")
    for col in ("called", "calls / s", "vs direct"):
        table.add_column(col, justify="left" if col == "called" else "right")
    table.add_row("directly from a Python loop (baseline)", f"{direct:,.0f}", "1")
    table.add_row(
        "as Python motionCost, from C++", f"{dispatched:,.0f}", f"{dispatched / direct:.2f}"
    )
    console.print(table)

    optimum = {name: r.objective for name, c, r, _ in grid_rows if c == 16}
    table = Table(
        title=f"plan() with refinement, default budgets, {TIME_LIMIT_S:g} s limit, all queries"
    )
    for col in (
        "planner",
        "objective / optimum (mean, worst)",
        "time (s, mean)",
        "motionCost calls / plan",
        "calls / s of planning",
    ):
        table.add_column(col, justify="left" if col == "planner" else "right")
    for planner in PLANNERS:
        runs = [
            plan(grid, start, goal, risk, planner=planner, time_limit_s=TIME_LIMIT_S)
            for _, grid, risk, start, goal in queries
        ]
        ratios = [
            r.objective / optimum[q[0]] if r.solved else np.inf
            for r, q in zip(runs, queries, strict=True)
        ]
        seconds = sum(r.planning_time_s for r in runs)
        calls = sum(r.motion_cost_calls for r in runs)
        table.add_row(
            planner,
            f"{np.mean(ratios):.3f}, {max(ratios):.3f}",
            f"{seconds / len(runs):.2f}",
            f"{calls / len(runs):,.0f}",
            f"{calls / seconds:,.0f}",
        )
    console.print(table)


if __name__ == "__main__":
    main()
