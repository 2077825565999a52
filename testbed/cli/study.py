"""``testbed alignability-vs-error``: does low alignability predict and precede
localisation error on a multi-lap drive?"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from testbed.cli.common import (
    ConfigOption,
    WorldOption,
    attributed_to,
    build_spec,
    pose_option,
    safe_name,
)
from testbed.terminal import console, err_console, friendly_errors, progress_bar
from worlds.errors import InputError


def register(app: typer.Typer) -> None:
    """Add the ``alignability-vs-error`` command to ``app``."""
    app.command("alignability-vs-error")(alignability_vs_error)


@friendly_errors
def alignability_vs_error(
    config_file: ConfigOption = None,
    world: WorldOption = None,
    route: Annotated[
        str | None, typer.Option(help="Route to lap (default: the world's default route).")
    ] = None,
    laps: Annotated[
        int | None, typer.Option(help="Traversals of the route, forth and back; default 4.")
    ] = None,
    lidar_range: Annotated[
        float | None, typer.Option(help="Lidar range (m), cropped to provoke errors; default 6.")
    ] = None,
    runs: Annotated[
        int | None,
        typer.Option(
            help="Runs (seeds 0..N-1; default 5); three or more add the Cramér-Rao check."
        ),
    ] = None,
    metrics_from: Annotated[
        str | None,
        typer.Option(
            help="'scan' (default): each step's actual scan at the MCL estimate; "
            "'map': the expected scan at the true pose."
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(help="Folder to write (default results/alignability-vs-error/<world>)."),
    ] = None,
    data: Annotated[
        Path | None,
        typer.Option(
            help="Real robot data instead of a simulated drive: a bag or CARMEN log, replayed "
            "with the spec's localiser (needs ground truth or --relations)."
        ),
    ] = None,
    map_yaml: Annotated[
        Path | None, typer.Option("--map", help="The data's map (a bag's default: map.yaml).")
    ] = None,
    relations: Annotated[
        Path | None, typer.Option(help="The data's .relations file: the error's reference.")
    ] = None,
    initial_pose: Annotated[
        str | None,
        typer.Option(help="The data's start x,y,yaw (default: the data's, else found globally)."),
    ] = None,
) -> None:
    """Correlation, ahead-of-time ROC-AUC and Granger tests of every metric against the error."""
    import numpy as np

    if data is not None:
        start = pose_option(initial_pose, "--initial-pose")
        _on_data(config_file, data, map_yaml, relations, start, out)
        return
    from testbed.studies.alignability import (
        METRICS,
        StudyConfig,
        lapped_config,
        run_study,
        write_study,
    )

    if runs is not None and runs < 1:
        raise InputError(f"must be at least 1, got {runs}", field="runs")
    overrides = {
        "world": world,
        "route": route,
        "laps": laps,
        "lidar.max_range_m": lidar_range,
        "seeds": None if runs is None else tuple(range(runs)),
        "metrics_from": metrics_from,
    }
    config = build_spec(StudyConfig, config_file, overrides)
    with attributed_to(config_file, overrides):
        limit = lapped_config(config, config.seeds[0]).time_limit_s  # checks the route too
    with (
        attributed_to(config_file, overrides),
        progress_bar(
            "[bold]{task.description}[/]",
            "{task.completed:.0f}/{task.total:.0f} s simulated",
            elapsed=True,
        ) as bar,
    ):
        n = len(config.seeds)
        tasks = [bar.add_task(f"run {k + 1}/{n}", total=limit) for k in range(n)]
        study = run_study(config, progress=lambda i, t, _: bar.update(tasks[i], completed=t))
    if out is None:
        out = Path("results/alignability-vs-error") / safe_name(config.world)
    paths = write_study(study, out)

    drives = ", ".join(
        f"{r.result.distance_m:.0f} m {r.result.outcome} "
        f"(APE rmse {r.result.summary().ape_rmse_m:.2f} m)"
        for r in study.runs
    )
    table = Table(
        title=f"{config.world}, {config.laps} laps, lidar {config.lidar.max_range_m:g} m, "
        f"metrics from {config.metrics_from}"
    )
    for col in (
        "metric",
        "spearman rho",
        "AUROC",
        "runs rejecting",
        "Fisher p metric->error",
        "Fisher p error->metric",
    ):
        table.add_column(
            col, justify="left" if col == "metric" else "right", no_wrap=col == "metric"
        )
    alpha = config.granger.alpha
    for name in METRICS:
        rho = np.nanmean([r.correlation[name].spearman_rho for r in study.runs])
        auc = np.nanmean([r.correlation[name].auroc for r in study.runs])
        tested = [r.granger[name] for r in study.runs if name in r.granger]
        per_run = f"{sum(g.causes for g in tested)}/{len(tested)}"
        forward, reverse = study.combined_p.get(name, (float("nan"), float("nan")))
        mark = " *" if forward < alpha else ""
        table.add_row(
            name, f"{rho:.3f}", f"{auc:.3f}", per_run, f"{forward:.1e}{mark}", f"{reverse:.1e}"
        )
    console.print(f"runs: {drives}")
    console.print(table)
    console.print(
        f"* rejects 'no Granger causality' at {alpha} (chi-square SSR test on the log scale, "
        "Fisher over runs); per-run p-values and lags in granger.csv"
    )
    if study.crb is not None:
        c = study.crb
        console.print(
            f"Cramér-Rao check: MCL error std over runs >= the bound in "
            f"{c.fraction_at_or_above:.0%} of {len(c.progress_m)} route bins, "
            f"{c.fraction_constrained:.0%} of those where one scan constrains every direction"
        )
    console.print(f"wrote {', '.join(str(p) for p in paths.values())}")


def _on_data(
    config_file: Path | None,
    data: Path,
    map_yaml: Path | None,
    relations: Path | None,
    start: list[float] | None,
    out: Path | None,
) -> None:
    """The study on replayed robot data (:mod:`testbed.studies.alignability_data`)."""
    import numpy as np

    from testbed.experiments.spec import ExperimentConfig
    from testbed.studies.alignability import METRICS
    from testbed.studies.alignability_data import run_data_study

    config = build_spec(ExperimentConfig, config_file, {})
    out = out or Path("results/alignability-vs-error") / safe_name(data.name)
    with attributed_to(config_file, {}), err_console.status(f"replaying {data}"):
        study, replay, paths = run_data_study(data, map_yaml, config, out, relations, start)
    console.print(
        f"{data.name}: {len(replay.t_s)} scans replayed with {config.localiser.name} "
        f"(start {replay.start_from}); error from the {study.reference}: {len(study.t_s)} "
        f"points, median {np.median(study.error_m):.3f} m, ROC-AUC threshold "
        f"{study.failure_m:.3f} m (90th percentile)"
    )
    table = Table(title=f"alignability at the estimate vs the error, {data.name}")
    for col in ("metric", "spearman rho", "AUROC", "p metric->error", "p error->metric", "lag"):
        table.add_column(col, justify="left" if col == "metric" else "right")
    for name in METRICS:
        c, g = study.correlation[name], study.granger.get(name)
        tested = (
            ["-", "-", "-"]
            if g is None
            else [f"{g.p_value:.1e}", f"{g.reverse_p_value:.1e}", str(g.lag)]
        )
        table.add_row(name, f"{c.spearman_rho:.3f}", f"{c.auroc:.3f}", *tested)
    console.print(table)
    console.print(f"wrote {', '.join(str(p) for p in paths.values())} and {replay.folder}")
