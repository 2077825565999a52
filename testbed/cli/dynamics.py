"""``testbed dynamics-map``: a map of dynamics from trajectory files (CLiFF CSV, NPZ, figure)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from testbed.terminal import console, friendly_errors


def register(app: typer.Typer) -> None:
    """Add the ``dynamics-map`` command to ``app``."""
    app.command("dynamics-map")(dynamics_map)


@friendly_errors
def dynamics_map(
    traj: Annotated[
        list[Path],
        typer.Argument(
            help="Trajectory files: ETH/UCY frame files (frame id x y) or THÖR-style CSVs "
            "(time,id,x,y[,speed,angle]); several = several recordings of one scene."
        ),
    ],
    out: Annotated[Path, typer.Option(help="Folder to write.")] = Path("results/dynamics"),
    resolution: Annotated[float, typer.Option(help="Cell side of the map (m).")] = 1.0,
    columns: Annotated[
        str | None,
        typer.Option(
            help="Column map, comma-separated (e.g. 'time,id,x,y,-,-'), or a layout: "
            "eth_ucy, obsmat, thor, atc. Default: the header, else by file type."
        ),
    ] = None,
    frame_period: Annotated[
        float | None,
        typer.Option(help="Seconds per frame of frame-numbered files (default UCY's 0.04)."),
    ] = None,
    as_json: Annotated[
        bool, typer.Option("--json", help="Print summary.json instead of the table.")
    ] = False,
) -> None:
    """Map of dynamics (intensity and CLiFF flow mixtures per cell) from trajectory files."""
    from testbed.studies.dynamics_map import run
    from worlds.records import dumps

    column_map = None
    if columns is not None:
        names = tuple(c.strip() for c in columns.split(","))
        column_map = names[0] if len(names) == 1 else names
    summary = run(
        traj, out, resolution_m=resolution, columns=column_map, frame_period_s=frame_period
    )
    if as_json:
        typer.echo(dumps(summary))
        return
    h, w = summary.shape
    table = Table(title=f"map of dynamics ({w} x {h} cells of {summary.resolution_m:g} m)")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("rows / people", f"{summary.rows} / {summary.people}")
    table.add_row("watched", f"{summary.observed_s:.1f} s")
    table.add_row(
        "cells visited / with flow", f"{summary.cells_visited} / {summary.cells_with_flow}"
    )
    table.add_row("max intensity", f"{summary.intensity_max:.3g} people/m²/s")
    sectors = sorted(summary.flow_sectors.items(), key=lambda kv: -kv[1])[:3]
    table.add_row("main flow sectors", ", ".join(f"{s} {v:.0%}" for s, v in sectors))
    table.add_row("time", f"{summary.seconds:.2f} s")
    console.print(table)
    console.print(f"results: {out}")
