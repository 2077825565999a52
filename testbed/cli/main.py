"""The ``testbed`` command line: a thin shell over library functions.

Heavy imports (pybullet, matplotlib, numba) happen inside the commands, so ``--help`` is fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from testbed.cli import alignability, coral, map_quality, plan, study
from testbed.cli.common import WorldArg, console, err_console, friendly_errors, safe_name
from worlds.errors import InputError

app = typer.Typer(
    help="Simulation-in-the-loop testbed for risk-aware robot navigation.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
world_app = typer.Typer(help="List and inspect worlds.", no_args_is_help=True)
app.add_typer(world_app, name="world")
plan.register(app)
alignability.register(app)
study.register(app)
map_quality.register(app)
coral.register(app)


@world_app.command("list")
@friendly_errors
def world_list() -> None:
    """List shipped worlds and world generators."""
    from worlds.catalog import shipped_worlds
    from worlds.generators import GENERATOR_PARAMS
    from worlds.world import load_world

    table = Table(title="Shipped worlds")
    for col in ("name", "size (m)", "obstacles", "waypoints", "routes", "pairs", "made by"):
        table.add_column(col)
    for name, path in shipped_worlds().items():
        w = load_world(path)
        made_by = w.meta.get("generator", "file")
        table.add_row(
            name,
            "{:g} x {:g}".format(*w.size_m),
            str(len(w.obstacles)),
            str(len(w.waypoints)),
            ", ".join(w.routes),
            str(len(w.pairs)),
            made_by,
        )
    console.print(table)
    gens = Table(title="Generators (use as NAME:key=value,...)")
    gens.add_column("name")
    gens.add_column("parameters (defaults)")
    for name, params in GENERATOR_PARAMS.items():
        gens.add_row(name, ", ".join(f"{k}={v}" for k, v in params().model_dump().items()))
    console.print(gens)


@world_app.command("show")
@friendly_errors
def world_show(
    world: WorldArg,
    out: Annotated[Path, typer.Option(help="PNG to write.")] = Path("results/world.png"),
    resolution: Annotated[float, typer.Option(help="Grid resolution (m).")] = 0.05,
    waypoint: Annotated[
        str | None,
        typer.Option(help="Waypoint to scan from (default: first of the default route)."),
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the lidar noise.")] = 0,
) -> None:
    """Render a world, its occupancy grid and one simulated scan from a waypoint."""
    import numpy as np

    from testbed.figures.runs import plot_world_overview
    from testbed.sim.simulator import Simulator
    from worlds import LidarSpec, OccupancyGrid
    from worlds.catalog import resolve_world
    from worlds.raycast import raycast

    w = resolve_world(world)
    grid = OccupancyGrid.from_world(w, resolution)
    pose = _scan_pose(w, grid, waypoint)
    spec = LidarSpec()
    with Simulator(w, lidar=spec, seed=seed) as sim:
        sim.reset(pose)
        scan = sim.scan()
    expected = raycast(grid, pose, spec)
    path = plot_world_overview(w, grid, scan, expected, out)
    both = np.isfinite(scan.ranges_m) & np.isfinite(expected)
    diff = np.abs(scan.ranges_m[both] - expected[both])
    table = Table(title=f"world {w.name}", show_header=False)
    table.add_row("size", "{:g} m x {:g} m".format(*w.size_m))
    table.add_row("obstacles", str(len(w.obstacles)))
    table.add_row(
        "waypoints / routes / pairs",
        f"{len(w.waypoints)} / {', '.join(w.routes) or '-'} / {len(w.pairs)}",
    )
    table.add_row(
        "grid",
        f"{grid.shape[1]} x {grid.shape[0]} cells at {resolution:g} m, "
        f"{grid.occupied.mean():.1%} occupied",
    )
    table.add_row("scan pose", "x={:.2f} y={:.2f} yaw={:.2f}".format(*pose))
    table.add_row("returns", f"{scan.valid.sum()} / {spec.beams} beams")
    if diff.size:
        table.add_row(
            "PyBullet vs grid |dr|",
            f"median {np.median(diff):.3f} m, p95 {np.percentile(diff, 95):.3f} m",
        )
    table.add_row("figure", str(path))
    console.print(table)


@app.command("drive")
@friendly_errors
def drive(
    config_file: Annotated[
        Path | None,
        typer.Option(
            "--config",
            help="Experiment YAML (sections lidar, odometry, mcl, control; see config.yaml "
            "in any results folder); the options below override it.",
        ),
    ] = None,
    world: Annotated[
        str | None, typer.Option(help=WorldArg.__metadata__[0].help + " Default: warehouse.")
    ] = None,
    route: Annotated[
        str | None, typer.Option(help="Route to drive (default: the world's first route).")
    ] = None,
    seed: Annotated[
        int | None, typer.Option(help="Seed of the simulator and the filter (default 0).")
    ] = None,
    particles: Annotated[
        int | None,
        typer.Option(
            help="MCL max_particles (and the initial cloud); min_particles becomes "
            "min(its default 500, this)."
        ),
    ] = None,
    lidar_range: Annotated[
        float | None,
        typer.Option(help="Lidar maximum range (m); default 30 (the source study cropped to 6)."),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Results folder (default results/drive/<world>-<route>-seed<k>)."),
    ] = None,
) -> None:
    """Drive a route in closed loop on the MCL estimate; write and summarise the results."""
    import dataclasses

    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from testbed.experiments.runner import ExperimentConfig, run_experiment, save_results
    from testbed.localisation.mcl import MCLConfig
    from worlds.world import read_yaml

    config = ExperimentConfig()
    if config_file is not None:
        try:
            config = ExperimentConfig.from_dict(read_yaml(config_file))
        except InputError as exc:
            raise exc.within(config_file) from None
    overrides = {"world": world, "route": route, "seed": seed}
    config = dataclasses.replace(config, **{k: v for k, v in overrides.items() if v is not None})
    if particles is not None:
        default_min = MCLConfig().min_particles
        config = dataclasses.replace(
            config,
            mcl=dataclasses.replace(
                config.mcl, max_particles=particles, min_particles=min(default_min, particles)
            ),
        )
    if lidar_range is not None:
        config = dataclasses.replace(
            config, lidar=dataclasses.replace(config.lidar, max_range_m=lidar_range)
        )
    with Progress(
        TextColumn("[bold]drive[/]"),
        BarColumn(),
        TextColumn("{task.completed:.1f} / {task.total:.0f} s simulated"),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    ) as bar:
        task = bar.add_task("drive", total=config.time_limit_s)
        result = run_experiment(config, progress=lambda t, _limit: bar.update(task, completed=t))
    if out is None:
        route_name = config.route if config.route is not None else "default"
        spec = config.world
        world_name = Path(spec).stem if spec.endswith((".yaml", ".yml")) else spec
        out = Path("results/drive") / f"{safe_name(world_name)}-{route_name}-seed{config.seed}"
    folder = save_results(result, config, out)
    s = result.summary()
    table = Table(title=f"drive {config.world} ({s['outcome']})", show_header=False)
    table.add_row("APE rmse / max", f"{s['ape_rmse_m']:.3f} m / {s['ape_max_m']:.3f} m")
    if "ape_mean_in_regions_m" in s:
        for stat in ("mean", "median"):
            table.add_row(
                f"APE {stat} in / outside regions",
                f"{s[f'ape_{stat}_in_regions_m']:.3f} m / "
                f"{s[f'ape_{stat}_outside_regions_m']:.3f} m",
            )
    table.add_row("APE heading rmse", f"{s['ape_heading_rmse_rad']:.4f} rad")
    rpe = s.get("rpe_rmse_m_per_m")
    table.add_row("RPE rmse", "-" if rpe is None else f"{rpe:.4f} m/m")
    table.add_row("distance", f"{s['distance_m']:.2f} m")
    table.add_row("duration", f"{s['duration_s']:.1f} s simulated, {result.wall_s:.1f} s wall")
    table.add_row("real-time factor", f"{s['real_time_factor']:.1f}x")
    table.add_row("outcome", s["outcome"])
    table.add_row("results", str(folder))
    console.print(table)


@app.command("compare")
@friendly_errors
def compare(
    world: Annotated[
        str, typer.Option(help=WorldArg.__metadata__[0].help + " Default: warehouse.")
    ] = "warehouse",
    seeds: Annotated[int, typer.Option(help="Runs per pair and planner (seeds 0..N-1).")] = 3,
    pairs: Annotated[
        str | None,
        typer.Option(help="Comma-separated indices of the world's pairs (default: all)."),
    ] = None,
    lidar_range: Annotated[
        float, typer.Option(help="The robot's lidar range (m); the source study cropped to 6.")
    ] = 6.0,
    layer: Annotated[str, typer.Option(help="Alignability layer of the cost map.")] = (
        "alpha_nobili"
    ),
    weight: Annotated[
        float | None, typer.Option(help="Risk weight: length + weight * integral of cost.")
    ] = None,
    planner: Annotated[str | None, typer.Option(help="OMPL planner (testbed plan --help).")] = None,
    time_limit: Annotated[float, typer.Option(help="Planning time limit per path (s).")] = 2.0,
    out: Annotated[Path, typer.Option(help="Results folder.")] = Path("results/compare"),
) -> None:
    """Risk-aware vs shortest paths, each driven closed loop on MCL: the main experiment."""
    import dataclasses

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from testbed.experiments.compare import CompareConfig, run_comparison, save_comparison

    config = CompareConfig(
        world=world,
        seeds=seeds,
        pairs=None if pairs is None else _int_list(pairs, "pairs"),
        lidar_range_m=lidar_range,
        layer=layer,
        time_limit_s=time_limit,
    )
    extra = {"weight": weight, "planner": planner}
    config = dataclasses.replace(config, **{k: v for k, v in extra.items() if v is not None})
    with Progress(
        TextColumn("[bold]{task.description}[/]"),
        BarColumn(),
        MofNCompleteColumn(),
        console=err_console,
        transient=True,
    ) as bar:
        tasks: dict[str, Any] = {}

        def report(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done)

        comparison = run_comparison(config, progress=report)
    folder = save_comparison(comparison, out)
    stats = comparison.stats()
    table = Table(title=f"{world}: shortest vs risk-aware, lidar {lidar_range:g} m, {seeds} seeds")
    table.add_column("pair", overflow="fold")
    for col in ("planner", "length (m)", "success", "APE rmse (m)", "APE max (m)"):
        table.add_column(col)
    for name, entry in stats["pairs"].items():
        for kind in ("shortest", "risk_aware"):
            e = entry[kind]
            table.add_row(
                name if kind == "shortest" else "",
                kind,
                f"{e['path_length_m']:.1f}",
                f"{e['success_rate']:.0%}",
                f"{e['ape_rmse_m']:.3f}",
                f"{e['ape_max_m']:.3f}",
            )
    console.print(table)
    test = stats["paired_tests_shortest_minus_risk_aware"]["ape_rmse_m"]
    p_value = test.get("wilcoxon_p")
    console.print(
        f"risk-aware paths had lower mean APE rmse in {stats['risk_aware_lower_error_pairs']} "
        f"of {stats['n_pairs']} pairs; paired Wilcoxon (shortest > risk-aware) over "
        f"{test['n']} runs: p = {'-' if p_value is None else f'{p_value:.3g}'}"
    )
    cache = "cached" if comparison.cost_map_cache_hit else "built"
    console.print(f"cost map {cache}; results in {folder} (summary.csv, stats.json, paths.png)")


def _int_list(text: str, field: str) -> tuple[int, ...]:
    """``"0,2,5"`` -> ``(0, 2, 5)``, or an InputError naming the option."""
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"expected comma-separated integers, got {text!r}", field=field) from None


@app.command("regress")
@friendly_errors
def regress(
    bounds: Annotated[
        Path | None,
        typer.Option(help="Bounds file (default: the test suite's tests/regression/bounds.yaml)."),
    ] = None,
    scenario: Annotated[
        list[str] | None, typer.Option(help="Run only this scenario (repeatable).")
    ] = None,
    update: Annotated[
        bool, typer.Option("--update", help="Re-record the bounds from this run, on purpose.")
    ] = False,
) -> None:
    """Run the localisation-error regression scenarios; print measured vs bound."""
    from testbed.experiments.regression import (
        DEFAULT_BOUNDS,
        load_bounds,
        run_regression,
        write_bounds,
    )

    loaded = load_bounds(DEFAULT_BOUNDS if bounds is None else bounds)
    with err_console.status("") as status:
        checks = run_regression(
            loaded, scenario, progress=lambda name: status.update(f"running {name}")
        )
    table = Table(title=f"localisation regression, APE in m ({loaded.path})")
    table.add_column("scenario", overflow="fold")
    for col in ("outcome", "APE rmse", "bound", "APE max", "bound", "result"):
        table.add_column(col)
    for c in checks:
        cells = []
        for metric in ("ape_rmse_m", "ape_max_m"):
            limit = c.limits[metric]
            cells += [f"{c.measured[metric]:.3f}", "-" if limit is None else f"{limit:.3f}"]
        if None in c.limits.values():
            verdict = "[yellow]unrecorded[/]"
        else:
            verdict = "[green]pass[/]" if c.passed else "[red]FAIL[/]"
        table.add_row(c.scenario.name, c.outcome, *cells, verdict)
    console.print(table)
    if update:
        console.print(f"re-recorded {len(checks)} scenario(s) in {write_bounds(loaded, checks)}")
    elif not all(c.passed for c in checks):
        raise typer.Exit(1)


def _scan_pose(w: Any, grid: Any, waypoint: str | None) -> Any:
    """The pose to scan from: a named waypoint, the default route's start, or the freest cell."""
    import numpy as np

    if waypoint is not None:
        return w.poses([waypoint])[0]
    if w.routes:
        return w.route_poses()[0]
    iy, ix = np.unravel_index(np.argmax(grid.distance_field), grid.shape)
    x, y = grid.cell_to_world([ix, iy])
    return np.array([x, y, 0.0])


def main() -> None:
    app()


if __name__ == "__main__":
    main()
