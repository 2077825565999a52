"""``testbed plan`` (one query: shortest, risk-aware and grid-optimal paths with a figure) and
``testbed plan-bench`` (OMPL benchmark logs and a Planner Arena database).

The query is :mod:`testbed.experiments.plan_query`, its figure
:mod:`testbed.figures.plans`. Heavy imports (ompl, numba, matplotlib) happen inside the
commands.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from rich.table import Table

from testbed.cli.common import WorldArg
from testbed.terminal import console, friendly_errors, progress_bar
from worlds.errors import InputError
from worlds.robot import RobotSpec

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from worlds import World

COST_HELP = (
    "Risk layer: 'open-space' (stand-in from the map's distance field), 'none' (shortest "
    "paths only) or an .npy file with one value >= 0 per grid cell (rows from the bottom)."
)
PLANNER_NAMES = "rrt_star, informed_rrt_star, bit_star, fmt_star"
WEIGHT_HELP = "Weight of the risk integral (metres of path per metre of risk 1); default 4."
RADIUS_HELP = (
    "Radius the obstacles are grown by (m): the robot's radius plus its planning margin "
    f"(worlds.robot.RobotSpec); {RobotSpec().planning_radius_m:g}."
)


def register(app: typer.Typer) -> None:
    """Add ``plan`` and ``plan-bench`` to the ``testbed`` app."""
    app.command("plan")(plan_command)
    app.command("plan-bench")(plan_bench_command)


@friendly_errors
def plan_command(
    world: WorldArg,
    pair: Annotated[int, typer.Option(help="Index of the world's start/goal pair.")] = 0,
    start: Annotated[str | None, typer.Option(help="Start 'x,y' (m), instead of a pair.")] = None,
    goal: Annotated[str | None, typer.Option(help="Goal 'x,y' (m), instead of a pair.")] = None,
    planner: Annotated[
        str | None, typer.Option(help=f"Planner, {PLANNER_NAMES} (default rrt_star).")
    ] = None,
    cost: Annotated[str, typer.Option(help=COST_HELP)] = "open-space",
    weight: Annotated[float | None, typer.Option(help=WEIGHT_HELP)] = None,
    time_limit: Annotated[float | None, typer.Option(help="Time limit per plan (s); 5.")] = None,
    iterations: Annotated[
        int | None, typer.Option(help="Iteration budget (default: the planner's).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of OMPL's sampler.")] = 0,
    resolution: Annotated[float, typer.Option(help="Grid resolution (m).")] = 0.05,
    robot_radius: Annotated[float | None, typer.Option(help=RADIUS_HELP)] = None,
    out: Annotated[
        Path | None, typer.Option(help="PNG to write (default results/plan/<world>.png).")
    ] = None,
) -> None:
    """Plan one query shortest and risk-aware with OMPL, against the exact grid optimum."""
    from planners import cost_ratio
    from testbed.experiments.plan_query import RISK_AWARE, SHORTEST, plan_query, query_poses
    from worlds.catalog import resolve_world

    w = resolve_world(world)
    s, g, label = query_poses(
        w,
        pair,
        None if start is None else _point(start, "start"),
        None if goal is None else _point(goal, "goal"),
    )
    out = Path("results/plan") / f"{_safe(w.name)}-{label}.png" if out is None else out
    with progress_bar("[bold]plan[/] {task.description}", elapsed=True) as bar:
        task = bar.add_task("", total=None)
        query = plan_query(
            w,
            s,
            g,
            label,
            cost=cost,
            resolution_m=resolution,
            seed=seed,
            out=out,
            progress=lambda step, done, total: bar.update(
                task, description=step, completed=done, total=total
            ),
            **_given(
                planner=planner,
                weight=weight,
                time_limit_s=time_limit,
                max_iterations=iterations,
                robot_radius_m=robot_radius,
            ),
        )
    results, reference = query.plans, query.reference
    planner_name = results[SHORTEST].planner
    table = Table(title=f"plan {w.name} {label} ({planner_name}, weight {reference.weight:g})")
    for col in (
        "path",
        "status",
        "length (m)",
        "cost integral",
        "objective",
        "/ grid opt.",
        "time (s)",
        "motionCost calls",
    ):
        table.add_column(col, justify="left" if col in ("path", "status") else "right")
    for name, r in results.items():
        objective = r.length_m + reference.weight * r.cost_integral
        table.add_row(
            name,
            r.status,
            f"{r.length_m:.2f}",
            f"{r.cost_integral:.2f}",
            f"{objective:.2f}",
            f"{objective / reference.objective:.3f}" if r.solved else "-",
            f"{r.planning_time_s:.2f}",
            str(r.motion_cost_calls),
        )
    console.print(table)
    if RISK_AWARE in results and results[RISK_AWARE].solved:
        ratio = cost_ratio(results[RISK_AWARE], reference)
        console.print(f"risk-aware OMPL / grid optimum: {ratio:.3f}; figure: {query.figure}")
    else:
        console.print(f"figure: {query.figure}")


@friendly_errors
def plan_bench_command(
    world: WorldArg,
    pairs: Annotated[str, typer.Option(help="Comma-separated pair indices, or 'all'.")] = "0",
    planners: Annotated[
        str, typer.Option(help=f"Comma-separated planners, or 'all' ({PLANNER_NAMES}).")
    ] = "all",
    runs: Annotated[int, typer.Option(help="Runs per planner and pair.")] = 5,
    time_limit: Annotated[float, typer.Option(help="Time limit per run (s).")] = 1.0,
    cost: Annotated[str, typer.Option(help=COST_HELP)] = "open-space",
    weight: Annotated[float | None, typer.Option(help=WEIGHT_HELP)] = None,
    seed: Annotated[int, typer.Option(help="Seed of OMPL's sampler.")] = 0,
    resolution: Annotated[float, typer.Option(help="Grid resolution (m).")] = 0.05,
    robot_radius: Annotated[float | None, typer.Option(help=RADIUS_HELP)] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help="Folder for the logs and benchmark.db (default results/plan-bench/<world>)."
        ),
    ] = None,
) -> None:
    """OMPL Benchmark runs per pair: logs and a Planner Arena SQLite database."""
    from planners import PLANNERS
    from planners.benchmark import BenchmarkConfig, make_query, run_benchmark
    from testbed.experiments.plan_query import cost_layer
    from worlds import OccupancyGrid
    from worlds.catalog import resolve_world

    w = resolve_world(world)
    grid = OccupancyGrid.from_world(w, resolution)
    names = tuple(PLANNERS) if planners == "all" else tuple(_items(planners))
    config = BenchmarkConfig(
        planners=names,
        runs=runs,
        time_limit_s=time_limit,
        seed=seed,
        **_given(weight=weight, robot_radius_m=robot_radius),
    )
    queries = [
        make_query(f"{_safe(w.name)}-{a}-{b}", *w.poses([a, b])) for a, b in _pairs(w, pairs)
    ]
    out = Path("results/plan-bench") / _safe(w.name) if out is None else out
    with progress_bar("[bold]plan-bench[/]", "runs", count=True, elapsed=True) as bar:
        task = bar.add_task("runs", total=len(queries) * len(names) * runs)
        report = run_benchmark(
            grid,
            queries,
            cost_layer(cost, grid),
            config,
            out,
            progress=lambda done, _total: bar.update(task, completed=done),
        )
    table = Table(
        title=f"plan-bench {w.name}: {runs} runs x {time_limit:g} s, weight {config.weight:g}"
    )
    for col in (
        "pair",
        "planner",
        "solved",
        "best cost",
        "/ grid opt.",
        "within 10 %",
        "time to 10 % (s)",
    ):
        table.add_column(col, justify="left" if col in ("pair", "planner") else "right")
    for s in report.summaries:
        table.add_row(
            s.experiment.removeprefix(f"{_safe(w.name)}-"),
            s.planner,
            f"{s.solved}/{s.runs}",
            f"{s.best_cost_mean:.2f}",
            f"{s.ratio_mean:.3f}",
            f"{s.reached}/{s.runs}",
            f"{s.time_to_reach_s:.2f}" if np.isfinite(s.time_to_reach_s) else "never",
        )
    console.print(table)
    console.print(
        f"logs: {', '.join(str(p) for p in report.log_paths)}\n"
        f"Planner Arena database: {report.database} (open it at plannerarena.org)"
    )


def _pairs(world: World, spec: str) -> list[tuple[str, str]]:
    if not world.pairs:
        raise InputError(f"world {world.name!r} has no start/goal pairs", field="pairs")
    if spec == "all":
        return list(world.pairs)
    out = []
    for item in _items(spec):
        if not (item.isdigit() and int(item) < len(world.pairs)):
            raise InputError(
                f"no pair {item!r}", field="pairs", hint=f"use 0..{len(world.pairs) - 1} or all"
            )
        out.append(world.pairs[int(item)])
    return out


def _point(text: str, name: str) -> NDArray[np.float64]:
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        values = np.zeros(0)
    if values.shape != (2,):
        raise InputError(f"cannot read {text!r} as x,y", field=name, hint="e.g. 2.5,7.0")
    return values


def _given(**options: object) -> dict[str, object]:
    """The options the user set (the library's defaults apply to the rest)."""
    return {k: v for k, v in options.items() if v is not None}


def _items(spec: str) -> list[str]:
    return [s.strip() for s in spec.split(",") if s.strip()]


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)
