"""``testbed sweep`` and ``testbed report``: many comparisons into one database, and back."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.table import Table

from testbed.cli.common import JsonOption, print_json
from testbed.terminal import console, friendly_errors, progress_bar

if TYPE_CHECKING:
    from testbed.sweeps.report import SweepReport
    from testbed.sweeps.search import SearchOutcome

DEFAULT_DB = Path("results/experiments.db")


def register(app: typer.Typer) -> None:
    """Add the ``sweep`` and ``report`` commands to ``app``."""
    app.command("sweep")(sweep)
    app.command("report")(report)


@friendly_errors
def sweep(
    spec: Annotated[
        Path, typer.Argument(help="Sweep spec YAML (name, base, and grid and zip, or search).")
    ],
    db: Annotated[Path, typer.Option(help="Results database (SQLite).")] = DEFAULT_DB,
    workers: Annotated[
        int | None, typer.Option(help="Worker processes (default: every core); 1 runs inline.")
    ] = None,
    backend: Annotated[str, typer.Option(help="local (a process pool) or ray.")] = "local",
    address: Annotated[
        str | None, typer.Option(help="Ray cluster address (ray backend; default: start one).")
    ] = None,
    retry_failed: Annotated[bool, typer.Option(help="Run the runs that failed again.")] = False,
    json_out: JsonOption = False,
) -> None:
    """Run every run of a sweep, or every trial of a search, not yet in the database (rerun
    to resume)."""
    from testbed.sweeps.run import run_sweep
    from testbed.sweeps.search import run_search
    from testbed.sweeps.spec import load_sweep

    plan = load_sweep(spec)
    with progress_bar(
        "[bold]{task.description}[/]",
        "[red]{task.fields[failed]} failed[/]",
        count=True,
        elapsed=True,
        remaining=True,
    ) as bar:
        task = None

        def progress(done: int, failed: int, total: int) -> None:
            nonlocal task
            if task is None:  # runs already in the database do not count towards the ETA
                task = bar.add_task(plan.name, total=total, completed=done, failed=failed)
            bar.update(task, completed=done, failed=failed)

        common = {"workers": workers, "backend": backend, "address": address}
        if plan.config.search is not None:
            found = run_search(plan, db, progress=progress, **common)
        else:
            outcome = run_sweep(plan, db, retry_failed=retry_failed, progress=progress, **common)
    if plan.config.search is not None:
        _print_search(plan.name, db, found, json_out)
        return
    if json_out:
        print_json({"sweep": plan.name, "db": db, "outcome": outcome})
        return
    rate = outcome.done / outcome.wall_s * 60.0 if outcome.wall_s > 0 else 0.0
    console.print(
        f"{plan.name}: {outcome.total} runs over {len(plan.points)} points; "
        f"{outcome.skipped} already in {db}, {outcome.done} done, {outcome.failed} failed "
        f"in {outcome.wall_s:.0f} s ({rate:.1f} runs/min)",
        highlight=False,
    )
    if outcome.failed:
        console.print(
            "[yellow]failed runs keep their error in the runs table; --retry-failed reruns them"
        )
    console.print(f"testbed report {db} --sweep {plan.name}", highlight=False)


def _print_search(name: str, db: Path, found: SearchOutcome, json_out: bool) -> None:
    if json_out:
        print_json({"sweep": name, "db": db, "outcome": found})
        return
    console.print(
        f"{name}: {found.trials} trials ({found.resumed} already in {db}); "
        f"{found.runs_done} runs done, {found.runs_failed} failed now in {found.wall_s:.0f} s",
        highlight=False,
    )
    if found.best_number is not None:
        values = ", ".join(
            f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}"
            for k, v in found.best_params.items()
        )
        console.print(
            f"best: trial {found.best_number}, {values}: objective {found.best_value:.4g}",
            highlight=False,
        )
    console.print(f"testbed report {db} --sweep {name}", highlight=False)


@friendly_errors
def report(
    db: Annotated[Path, typer.Argument(help="Results database (testbed sweep --db).")],
    sweep_name: Annotated[
        str | None, typer.Option("--sweep", help="Sweep to report (default: the latest).")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="Folder (default: results/<sweep>).")] = None,
    json_out: JsonOption = False,
) -> None:
    """Tables by swept field, paired tests, pareto.png and CSV from a results database."""
    from testbed.sweeps.report import build_report, save_report

    result = build_report(db, sweep_name)
    folder = save_report(result, out if out is not None else Path("results") / result.sweep)
    if json_out:
        print_json({"sweep": result.sweep, "groups": result.groups, "results": folder})
        return
    table = Table(title=f"{result.sweep}: {result.n_runs} runs ({result.n_failed} failed)")
    for col in (*result.fields, "planner", "runs", "APE rmse mean (m)", "median (m)"):
        table.add_column(col)
    for col in ("success", "collisions", "length (m)", "overhead", "Wilcoxon p"):
        table.add_column(col)
    for g in result.groups:
        p = g.wilcoxon_p
        table.add_row(
            *(f"{v:g}" if isinstance(v, float) else str(v) for v in g.values.values()),
            g.planner,
            str(g.runs),
            f"{g.ape_rmse_mean_m:.3f}",
            f"{g.ape_rmse_median_m:.3f}",
            f"{g.success_rate:.0%}",
            str(g.collisions),
            f"{g.path_length_m:.1f}",
            f"{g.length_overhead:+.0%}",
            "-" if p is None else f"{p:.3g}",
        )
    console.print(table)
    for knee in result.knees:
        console.print(
            f"knee of the front, {knee.world} lidar {knee.lidar_range_m:g} m: "
            f"weight {knee.weight:g} (APE rmse {knee.ape_rmse_m:.3f} m, "
            f"length {knee.length_overhead:+.0%})",
            highlight=False,
        )
    if result.trials is not None:
        _print_trials(result)
    console.print(f"results in {folder} (groups.csv, runs.csv, pareto.png)", highlight=False)


def _print_trials(result: SweepReport) -> None:
    """A search's history and its best trial."""
    assert result.trials is not None
    table = Table(title=f"{result.sweep}: search history")
    for col in result.trials.columns:
        table.add_column(col.replace("_", " "))
    for row in result.trials.itertuples(index=False):
        table.add_row(*(f"{v:.4g}" if isinstance(v, float) else str(v) for v in row))
    console.print(table)
    best = result.best_trial
    if best is not None:
        values = ", ".join(
            f"{f} = {best[f]:.4g}" if isinstance(best[f], float) else f"{f} = {best[f]}"
            for f in result.fields
        )
        console.print(
            f"best: trial {int(best.number)}, {values}: objective {best.value:.4g} "
            "(trials.csv, search.png)",
            highlight=False,
        )
