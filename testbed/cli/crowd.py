"""``testbed crowd-study``: MCL's error among people in the warehouse aisles, per density,
lidar range and sensor model (:mod:`testbed.studies.crowd`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from testbed.cli.common import ConfigOption, attributed_to, build_spec, numbers
from testbed.terminal import console, friendly_errors


def register(app: typer.Typer) -> None:
    """Add the ``crowd-study`` command to ``app``."""
    app.command("crowd-study")(crowd_study)


@friendly_errors
def crowd_study(
    config_file: ConfigOption = None,
    people: Annotated[
        str | None, typer.Option(help="People counts, comma-separated; default 0,10,20,40.")
    ] = None,
    ranges: Annotated[
        str | None, typer.Option(help="Lidar ranges (m), comma-separated; default 6,30.")
    ] = None,
    models: Annotated[
        str | None,
        typer.Option(help="Sensor models: likelihood_field,beam,beamskip (the default)."),
    ] = None,
    seeds: Annotated[int | None, typer.Option(help="Seeds 0..N-1 per cell; default 5.")] = None,
    workers: Annotated[int | None, typer.Option(help="Processes; default 1.")] = None,
    out: Annotated[Path, typer.Option(help="Folder to write.")] = Path("results/crowd-study"),
) -> None:
    """Drive the route among 0-40 people and tabulate MCL's APE rmse and lost episodes."""
    from testbed.studies.crowd import CrowdStudyConfig, run_crowd_study, write_crowd_study

    overrides = {
        "people": numbers(people, int, "people"),
        "lidar_ranges_m": numbers(ranges, float, "ranges"),
        "models": None if models is None else tuple(models.split(",")),
        "seeds": None if seeds is None else tuple(range(seeds)),
        "workers": workers,
    }
    config = build_spec(CrowdStudyConfig, config_file, overrides)

    def done(run) -> None:
        console.print(
            f"{run.lidar_range_m:g} m, {run.people} people, {run.model}, seed {run.seed}: "
            f"APE rmse {run.ape_rmse_m:.3f} m, {run.lost_episodes} lost",
            highlight=False,
        )

    with attributed_to(config_file, overrides):
        runs = run_crowd_study(config, done)
    for path in write_crowd_study(runs, config, out):
        console.print(f"wrote {path}", highlight=False)
