"""The ``testbed`` command line: a thin shell over library functions.

Heavy imports (pybullet, matplotlib, numba) happen inside the commands, so ``--help`` is fast.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from testbed.cli import (
    agents,
    alignability,
    bags,
    compare,
    coral,
    crowd,
    drive,
    dynamics,
    dynamics_study,
    map_quality,
    plan,
    regress,
    study,
    sweep,
)
from testbed.cli.common import WorldArg
from testbed.terminal import console, friendly_errors

app = typer.Typer(
    help="Simulation-in-the-loop testbed for risk-aware robot navigation.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        console.print(f"testbed {version('risk-aware-testbed')}", highlight=False)
        raise typer.Exit()


@app.callback()
def _options(
    _version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version."
        ),
    ] = False,
) -> None:
    """Simulation-in-the-loop testbed for risk-aware robot navigation."""


world_app = typer.Typer(help="List and inspect worlds.", no_args_is_help=True)
app.add_typer(world_app, name="world")
drive.register(app)
compare.register(app)
regress.register(app)
plan.register(app)
alignability.register(app)
study.register(app)
map_quality.register(app)
coral.register(app)
agents.register(app)
bags.register(app)
sweep.register(app)
dynamics.register(app)
dynamics_study.register(app)
crowd.register(app)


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


def _scan_pose(w: Any, grid: Any, waypoint: str | None) -> Any:
    """The pose to scan from: a named waypoint, the default route's start, or the map's most
    open spot."""
    import numpy as np

    from worlds.places import open_spot

    if waypoint is not None:
        return w.poses([waypoint])[0]
    if w.routes:
        return w.route_poses()[0]
    return np.array([*open_spot(grid), 0.0])


def main() -> None:
    app()


if __name__ == "__main__":
    main()
