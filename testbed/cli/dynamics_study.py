"""``testbed dynamics-study``: planning around the crowd with a map of dynamics built from
training runs (:mod:`testbed.studies.dynamics_study`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from testbed.cli.common import (
    ConfigOption,
    JsonOption,
    attributed_to,
    build_spec,
    numbers,
    print_json,
)
from testbed.terminal import console, friendly_errors, progress_bar


def register(app: typer.Typer) -> None:
    """Add the ``dynamics-study`` command to ``app``."""
    app.command("dynamics-study")(dynamics_study)


@friendly_errors
def dynamics_study(
    config_file: ConfigOption = None,
    pairs: Annotated[
        str | None, typer.Option(help="Comma-separated indices of the world's pairs (all).")
    ] = None,
    seeds: Annotated[int | None, typer.Option(help="Test seeds 0..N-1; default 3.")] = None,
    train_seeds: Annotated[
        str | None, typer.Option(help="Training seeds, comma-separated; default 100,101.")
    ] = None,
    people: Annotated[int | None, typer.Option(help="People walking; default 30.")] = None,
    weight: Annotated[
        float | None, typer.Option(help="Weight of the map's cost in risk_dynamics; default 4.")
    ] = None,
    weights: Annotated[
        str | None, typer.Option(help="More weights for the Pareto, comma-separated; 1,16.")
    ] = None,
    out: Annotated[Path, typer.Option(help="Folder to write.")] = Path("results/dynamics-study"),
    json_out: JsonOption = False,
) -> None:
    """shortest vs risk_aware vs risk_dynamics among people: intrusions, APE, length."""
    from testbed.studies.dynamics_study import (
        DynamicsStudyConfig,
        run_dynamics_study,
        table,
        write_dynamics_study,
    )

    overrides = {
        "pairs": numbers(pairs, int, "pairs"),
        "seeds": seeds,
        "train_seeds": numbers(train_seeds, int, "train_seeds"),
        "actors.people": people,
        "planner.dynamics_weight": weight,
        "dynamics_weights": numbers(weights, float, "weights"),
    }
    config = build_spec(DynamicsStudyConfig, config_file, overrides)
    with (
        attributed_to(config_file, overrides),
        progress_bar("[bold]{task.description}[/]", count=True, elapsed=True) as bar,
    ):
        tasks: dict[str, Any] = {}

        def report(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done)

        study = run_dynamics_study(config, out, progress=report)
    files = write_dynamics_study(study, out)
    if json_out:
        print_json({"summary": files["summary"], "table": files["table"], "results": out})
        return
    console.print(table(study), highlight=False)
    console.print(f"results in {out}", highlight=False)
