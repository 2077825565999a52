"""``testbed drive``: one closed-loop run on the localiser's estimate, and its results folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from testbed.cli.common import (
    ConfigOption,
    JsonOption,
    LocaliserOption,
    WorldOption,
    attributed_to,
    build_spec,
    print_json,
    safe_name,
)
from testbed.terminal import console, friendly_errors, progress_bar


def register(app: typer.Typer) -> None:
    """Add the ``drive`` command to ``app``."""
    app.command("drive")(drive)


@friendly_errors
def drive(
    config_file: ConfigOption = None,
    world: WorldOption = None,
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
            "min(its value, 500 by default, and this)."
        ),
    ] = None,
    lidar_range: Annotated[
        float | None,
        typer.Option(help="Lidar maximum range (m); default 30 (the source study cropped to 6)."),
    ] = None,
    localiser: LocaliserOption = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Results folder (default results/drive/<world>-<route>-seed<k>)."),
    ] = None,
    json_out: JsonOption = False,
    animate: Annotated[
        bool,
        typer.Option(
            help="Also write run.gif: the robot, its scan, its estimate and the actors, "
            "step by step."
        ),
    ] = False,
) -> None:
    """Drive a route in closed loop on the localiser's estimate; write and summarise the
    results."""
    from testbed.experiments.results import save_results
    from testbed.experiments.runner import run_experiment
    from testbed.experiments.spec import ExperimentConfig
    from worlds.config import from_mapping

    overrides = {
        "world": world,
        "route": route,
        "seed": seed,
        "lidar.max_range_m": lidar_range,
        "localiser.name": localiser,
    }
    config = build_spec(ExperimentConfig, config_file, overrides)
    if particles is not None:
        mcl = {
            "max_particles": particles,
            "min_particles": min(config.mcl.min_particles, particles),
        }
        config = from_mapping(ExperimentConfig, {"mcl": mcl}, config)
    with (
        attributed_to(config_file, overrides),
        progress_bar(
            "[bold]drive[/]", "{task.completed:.1f} / {task.total:.0f} s simulated", elapsed=True
        ) as bar,
    ):
        task = bar.add_task("drive", total=config.time_limit_s)
        scans: list = []
        result = run_experiment(
            config,
            progress=lambda t, _limit: bar.update(task, completed=t),
            on_step=(lambda step: scans.append(step.scan.points_world())) if animate else None,
        )
    if out is None:
        route_name = config.route if config.route is not None else "default"
        spec = config.world
        world_name = Path(spec).stem if spec.endswith((".yaml", ".yml")) else spec
        out = Path("results/drive") / f"{safe_name(world_name)}-{route_name}-seed{config.seed}"
    folder = save_results(result, config, out)
    if animate:
        from testbed.figures.animation import animate_run

        animate_run(
            result.world,
            result.grid,
            result.t_s,
            result.pose_true,
            result.pose_est,
            scans,
            folder / "run.gif",
            result.actors,
            config.robot.radius_m,
        )
    s = result.summary()
    if json_out:
        print_json({"summary": s, "results": folder})
        return
    table = Table(title=f"drive {config.world} ({s.outcome})", show_header=False)
    table.add_row("APE rmse / max", f"{s.ape_rmse_m:.3f} m / {s.ape_max_m:.3f} m")
    if s.ape_mean_in_regions_m is not None:
        table.add_row(
            "APE mean in / outside regions",
            f"{s.ape_mean_in_regions_m:.3f} m / {s.ape_mean_outside_regions_m:.3f} m",
        )
        table.add_row(
            "APE median in / outside regions",
            f"{s.ape_median_in_regions_m:.3f} m / {s.ape_median_outside_regions_m:.3f} m",
        )
    table.add_row("APE heading rmse", f"{s.ape_heading_rmse_rad:.4f} rad")
    rpe = s.rpe_rmse_m_per_m
    table.add_row("RPE rmse", "-" if rpe is None else f"{rpe:.4f} m/m")
    table.add_row("distance", f"{s.distance_m:.2f} m")
    table.add_row("duration", f"{s.duration_s:.1f} s simulated, {result.wall_s:.1f} s wall")
    table.add_row("real-time factor", f"{s.real_time_factor:.1f}x")
    table.add_row("outcome", s.outcome)
    table.add_row("results", str(folder))
    console.print(table)
