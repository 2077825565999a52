"""``testbed regress``: localisation-error regression scenarios, K seeds each, against bounds."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from testbed.cli.common import JsonOption, print_json
from testbed.terminal import console, err_console, friendly_errors


def register(app: typer.Typer) -> None:
    """Add the ``regress`` command to ``app``."""
    app.command("regress")(regress)


@friendly_errors
def regress(
    bounds: Annotated[
        Path | None,
        typer.Option(help="Bounds file (default: the test suite's tests/regression/bounds.yaml)."),
    ] = None,
    scenario: Annotated[
        list[str] | None, typer.Option(help="Run only this scenario (repeatable).")
    ] = None,
    localiser: Annotated[
        list[str] | None,
        typer.Option(
            help="Localiser to check (repeatable): mcl, icp_ekf, or your class as "
            "module:Class / file.py:Class. Default: every localiser the file has bounds for."
        ),
    ] = None,
    workers: Annotated[
        int, typer.Option(min=1, help="Processes running seeds in parallel (same results).")
    ] = 1,
    junit: Annotated[
        Path | None, typer.Option(help="Also write the checks as JUnit XML here (for CI).")
    ] = None,
    update: Annotated[
        bool, typer.Option("--update", help="Re-record the bounds from this run, on purpose.")
    ] = False,
    json_out: JsonOption = False,
) -> None:
    """Run each scenario over the file's seeds (5 by default); compare the medians of APE rmse
    and max and the failure rate with the recorded bounds.

    Exit status 1 when a check regresses or is unrecorded (unless --update), 2 on bad input.
    """
    from testbed.studies.regression import (
        DEFAULT_BOUNDS,
        load_bounds,
        run_regression,
        write_bounds,
    )
    from testbed.studies.regression_junit import write_junit

    loaded = load_bounds(DEFAULT_BOUNDS if bounds is None else bounds)
    with err_console.status("") as status:
        checks = run_regression(
            loaded,
            scenario,
            localiser,
            workers=workers,
            progress=lambda label: status.update(f"ran {label}"),
        )
    written = write_bounds(loaded, checks) if update else None
    report = None if junit is None else write_junit(checks, junit)
    passed = all(c.passed for c in checks)
    if json_out:
        print_json(
            {
                "bounds": loaded.path,
                "seeds": loaded.seeds,
                "passed": passed,
                "checks": [
                    {
                        "scenario": c.scenario.name,
                        "localiser": c.localiser,
                        "measured": c.measured.plain(),
                        "median_interval_95": c.intervals,
                        "limits": c.limits,
                        "failure_limit": c.failure_limit,
                        "outcomes": [r.outcome for r in c.runs],
                        "regressions": c.regressions,
                        "passed": c.passed,
                    }
                    for c in checks
                ],
                "junit": report,
                "rerecorded": written,
            }
        )
    else:
        console.print(_table(loaded, checks))
        if report is not None:
            console.print(f"JUnit report: {report}")
        if written is not None:
            console.print(f"re-recorded {len(checks)} check(s) in {written}")
    if written is None and not passed:
        raise typer.Exit(1)


def _table(bounds, checks: list) -> Table:
    table = Table(
        title=f"localisation regression over {bounds.seeds} seeds, APE in m ({bounds.path}); "
        "median [95% bootstrap interval] vs the bound on the median; replayed data with "
        "relations (rel.): mean relation error, translational (m) and rotational (deg)"
    )
    for col in ("scenario", "localiser", "APE rmse", "bound", "APE max", "bound", "failed"):
        table.add_column(col, overflow="fold")
    table.add_column("result")
    for c in checks:
        cells = []
        for metric in c.scenario.metrics:
            low, high = c.intervals[metric]
            median = c.measured.stats[metric]["median"]
            kind = "rel. " if metric.startswith("relations") else ""
            cells += [
                f"{kind}{median:.3f} [{low:.3f}, {high:.3f}]",
                "-" if c.limits is None else f"{c.limits[metric]:.3f}",
            ]
        failed = f"{c.measured.failure_rate:.0%}"
        if c.failure_limit is not None:
            failed += f" (bound {c.failure_limit:.0%})"
        if not c.recorded:
            verdict = "[yellow]unrecorded[/]"
        else:
            verdict = "[green]pass[/]" if c.passed else "[red]REGRESSED[/]"
        table.add_row(c.scenario.name, c.localiser, *cells, failed, verdict)
    return table
