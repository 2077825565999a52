"""``testbed sweep`` and ``testbed report``: many comparisons into one database, and back."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from testbed.cli.common import JsonOption, print_json
from testbed.terminal import console, friendly_errors, progress_bar

DEFAULT_DB = Path("results/experiments.db")


def register(app: typer.Typer) -> None:
    """Add the ``sweep`` and ``report`` commands to ``app``."""
    app.command("sweep")(sweep)
    app.command("report")(report)


@friendly_errors
def sweep(
    spec: Annotated[Path, typer.Argument(help="Sweep spec YAML (name, base, grid, zip).")],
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
    """Run every run of a sweep not yet in the database (rerun to resume)."""
    from testbed.sweeps.run import run_sweep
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

        outcome = run_sweep(
            plan,
            db,
            workers=workers,
            backend=backend,
            address=address,
            retry_failed=retry_failed,
            progress=progress,
        )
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
    console.print(f"results in {folder} (groups.csv, runs.csv, pareto.png)", highlight=False)
