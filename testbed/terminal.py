"""Terminal output of every command-line program (the CLI and the scripts).

Two rich consoles (results on stdout, progress and errors on stderr) and the one
translation of library input errors into a red line and exit status 2.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import typer
from rich.console import Console

from worlds.errors import InputError

if TYPE_CHECKING:
    from rich.progress import Progress

# Piped output (a file, another program) is not cut at 80 columns: tables keep their width.
PIPED_WIDTH = 250


def _console(stderr: bool) -> Console:
    stream = sys.stderr if stderr else sys.stdout
    width = None if stream.isatty() else PIPED_WIDTH
    return Console(stderr=stderr, width=width, soft_wrap=stderr)


console = _console(stderr=False)
err_console = _console(stderr=True)


def progress_bar(
    label: str,
    *texts: str,
    count: bool = False,
    elapsed: bool = False,
    remaining: bool = False,
) -> Progress:
    """A rich progress bar on stderr that clears itself when the work is done.

    Columns, left to right: ``label``, the bar, ``done/total`` if ``count``, each of
    ``texts``, the elapsed time if ``elapsed``, the estimated time left if ``remaining``.

    Args:
        label: Rich markup; it may name task fields (``{task.description}``,
            ``{task.fields[name]}``), as may each of ``texts``.
        texts: Further text columns after the count.
        count: Show ``done/total`` as whole numbers.
        elapsed: Show the time since the start.
        remaining: Show the estimated time left.

    Returns:
        The bar, to be used as a context manager.
    """
    from rich import progress

    columns: list[Any] = [progress.TextColumn(label), progress.BarColumn()]
    if count:
        columns.append(progress.MofNCompleteColumn())
    columns.extend(progress.TextColumn(t) for t in texts)
    if elapsed:
        columns.append(progress.TimeElapsedColumn())
    if remaining:
        columns += [progress.TextColumn("ETA"), progress.TimeRemainingColumn()]
    return progress.Progress(*columns, console=err_console, transient=True)


def friendly_errors(command: Callable[..., Any]) -> Callable[..., Any]:
    """Turn library input errors into one red line and exit status 2."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except InputError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False)
            raise typer.Exit(2) from None

    return wrapper
