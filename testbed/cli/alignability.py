"""``testbed alignability``: build (or load from the cache) a world's alignability map."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from testbed.cli.common import WorldArg, console, err_console, friendly_errors, safe_name


def register(app: typer.Typer) -> None:
    """Add the ``alignability`` command to ``app``."""
    app.command("alignability")(alignability)


@friendly_errors
def alignability(
    world: Annotated[str, typer.Option(help=WorldArg.__metadata__[0].help)] = "warehouse",
    resolution: Annotated[float, typer.Option(help="Layer cell size (m).")] = 0.5,
    grid_resolution: Annotated[
        float, typer.Option(help="Cell size of the robot's map the rays are cast on (m).")
    ] = 0.05,
    lidar_range: Annotated[
        float | None, typer.Option(help="Lidar maximum range (m); default the experiment's 30 m.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Folder to write (default results/alignability/<world>).")
    ] = None,
    cache_dir: Annotated[
        Path | None,
        typer.Option(help="Cache folder (default $XDG_CACHE_HOME/risk-aware-testbed)."),
    ] = None,
) -> None:
    """Alignability layers of a world: NPZ, per-layer ROS map PGM + YAML, and a figure."""
    import dataclasses

    import numpy as np
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from quality.alignability_map import AlignabilityConfig, load_or_build, save_outputs
    from testbed.experiments.runner import ExperimentConfig
    from worlds import OccupancyGrid
    from worlds.catalog import resolve_world

    w = resolve_world(world)
    grid = OccupancyGrid.from_world(w, grid_resolution)
    lidar = ExperimentConfig().lidar
    if lidar_range is not None:
        lidar = dataclasses.replace(lidar, max_range_m=lidar_range)
    config = AlignabilityConfig(resolution_m=resolution)
    with Progress(
        TextColumn("[bold]alignability[/]"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("cells"),
        console=err_console,
        transient=True,
    ) as bar:
        task = bar.add_task("cells", total=None)
        built = load_or_build(
            grid,
            lidar,
            config,
            cache_dir=cache_dir,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    amap = built.map
    if out is None:
        out = Path("results/alignability") / safe_name(w.name)
    title = f"{w.name}: lidar {lidar.beams} beams, {lidar.max_range_m:g} m"
    paths = save_outputs(amap, grid, out, title=title)

    table = Table(title=f"alignability {w.name} ({amap.shape[1]} x {amap.shape[0]} cells)")
    for col in ("layer", "min", "median", "max"):
        table.add_column(col, justify="left" if col == "layer" else "right")
    for name in amap.names:
        v = amap.layer(name)[amap.evaluated]
        table.add_row(name, f"{v.min():.4g}", f"{np.median(v):.4g}", f"{v.max():.4g}")
    console.print(table)
    summary = Table(show_header=False)
    summary.add_row("cells evaluated", f"{int(amap.evaluated.sum())} at {resolution:g} m")
    summary.add_row("cache", "hit" if built.cache_hit else "miss (built and stored)")
    summary.add_row("time", f"{built.seconds:.2f} s")
    summary.add_row("cache file", str(built.path))
    summary.add_row("results", f"{paths['npz']}, {out / 'layers'}, {paths['figure']}")
    console.print(summary)
