"""``testbed alignability``: build (or load from the cache) a world's alignability map."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from testbed.cli.common import WORLD_HELP, safe_name
from testbed.terminal import console, friendly_errors, progress_bar


def register(app: typer.Typer) -> None:
    """Add the ``alignability`` command to ``app``."""
    app.command("alignability")(alignability)


@friendly_errors
def alignability(
    world: Annotated[str, typer.Option(help=WORLD_HELP)] = "warehouse",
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
    caster: Annotated[
        str,
        typer.Option(
            help="Expected scans: exact (worlds.raycast) or table (the grid's lookup table, "
            "1 degree bins, faster screening)."
        ),
    ] = "exact",
    dynamics_map: Annotated[
        Path | None,
        typer.Option(
            help="A map of dynamics (CLiFF CSV or XML, or dynamics-map's NPZ): also write its "
            "occlusion layer and its combination with --layer into <out>/occlusion."
        ),
    ] = None,
    layer: Annotated[
        str, typer.Option(help="The alignability layer the occlusion combines with.")
    ] = "alpha_nobili",
    as_json: Annotated[
        bool,
        typer.Option(
            "--json",
            help="Print a strict-JSON summary (layer statistics, cells, cache, files) "
            "instead of the tables.",
        ),
    ] = False,
) -> None:
    """Alignability layers of a world: NPZ, per-layer ROS map PGM + YAML, and a figure."""
    import dataclasses

    from quality.alignability.layers import AlignabilityConfig, AlignabilityMap
    from testbed.experiments.alignability_layers import alignability_layers
    from testbed.experiments.dynamics_layers import occlusion_layers
    from testbed.experiments.spec import ExperimentConfig
    from worlds.catalog import resolve_world
    from worlds.grid import OccupancyGrid
    from worlds.records import dumps

    w = resolve_world(world)
    lidar = ExperimentConfig().lidar
    if lidar_range is not None:
        lidar = dataclasses.replace(lidar, max_range_m=lidar_range)
    if out is None:
        out = Path("results/alignability") / safe_name(w.name)
    with progress_bar("[bold]alignability[/]", "cells", count=True, elapsed=True) as bar:
        task = bar.add_task("cells", total=None)
        report = alignability_layers(
            w,
            lidar,
            out,
            AlignabilityConfig(resolution_m=resolution, caster=caster),
            grid_resolution_m=grid_resolution,
            cache_dir=cache_dir,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    occlusion = None
    if dynamics_map is not None:
        occlusion = occlusion_layers(
            OccupancyGrid.from_world(w, grid_resolution),
            lidar,
            AlignabilityMap.load(report.cache_file),
            dynamics_map,
            out / "occlusion",
            layer,
            cache_dir=None if cache_dir is None else cache_dir / "occlusion",
            title=f"{w.name}: occlusion by the people of {dynamics_map.name}",
        )
    if as_json:
        typer.echo(dumps(report if occlusion is None else {**vars(report), "occlusion": occlusion}))
        return
    h, w_cells = report.shape
    table = Table(title=f"alignability {report.world} ({w_cells} x {h} cells)")
    for col in ("layer", "min", "median", "max"):
        table.add_column(col, justify="left" if col == "layer" else "right")
    for name, v in report.layers.items():
        table.add_row(name, f"{v.min:.4g}", f"{v.median:.4g}", f"{v.max:.4g}")
    console.print(table)
    paths = report.outputs
    summary = Table(show_header=False)
    summary.add_row("cells evaluated", f"{report.cells_evaluated} at {resolution:g} m")
    summary.add_row("cache", "hit" if report.cache_hit else "miss (built and stored)")
    summary.add_row("time", f"{report.seconds:.2f} s")
    summary.add_row("cache file", str(report.cache_file))
    summary.add_row("results", f"{paths['npz']}, {out / 'layers'}, {paths['figure']}")
    if occlusion is not None:
        summary.add_row(
            "occlusion",
            f"mean {occlusion.occlusion_mean:.3f}, max {occlusion.occlusion_max:.3f} over "
            f"{occlusion.cells_evaluated} cells ({'cached' if occlusion.cache_hit else 'built'}); "
            f"{occlusion.outputs['npz'].parent}",
        )
    console.print(summary)
