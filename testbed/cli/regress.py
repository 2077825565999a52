"""``testbed regress``: the localisation-error regression scenarios against their bounds."""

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
    update: Annotated[
        bool, typer.Option("--update", help="Re-record the bounds from this run, on purpose.")
    ] = False,
    json_out: JsonOption = False,
) -> None:
    """Run the localisation-error regression scenarios; print measured vs bound.

    Exit status 1 when a scenario fails (unless --update).
    """
    from testbed.experiments.regression import (
        DEFAULT_BOUNDS,
        load_bounds,
        run_regression,
        write_bounds,
    )

    loaded = load_bounds(DEFAULT_BOUNDS if bounds is None else bounds)
    with err_console.status("") as status:
        checks = run_regression(
            loaded, scenario, progress=lambda name: status.update(f"running {name}")
        )
    written = write_bounds(loaded, checks) if update else None
    passed = all(c.passed for c in checks)
    if json_out:
        print_json(
            {
                "bounds": loaded.path,
                "passed": passed,
                "scenarios": [
                    {
                        "name": c.scenario.name,
                        "outcome": c.outcome,
                        "measured": c.measured,
                        "limits": c.limits,
                        "passed": c.passed,
                    }
                    for c in checks
                ],
                "rerecorded": written,
            }
        )
    else:
        console.print(_table(loaded.path, checks))
        if written is not None:
            console.print(f"re-recorded {len(checks)} scenario(s) in {written}")
    if written is None and not passed:
        raise typer.Exit(1)


def _table(path: Path, checks: list) -> Table:
    table = Table(title=f"localisation regression, APE in m ({path})")
    table.add_column("scenario", overflow="fold")
    for col in ("outcome", "APE rmse", "bound", "APE max", "bound", "result"):
        table.add_column(col)
    for c in checks:
        cells = []
        for metric in ("ape_rmse_m", "ape_max_m"):
            limit = c.limits[metric]
            cells += [f"{c.measured[metric]:.3f}", "-" if limit is None else f"{limit:.3f}"]
        if None in c.limits.values():
            verdict = "[yellow]unrecorded[/]"
        else:
            verdict = "[green]pass[/]" if c.passed else "[red]FAIL[/]"
        table.add_row(c.scenario.name, c.outcome, *cells, verdict)
    return table
