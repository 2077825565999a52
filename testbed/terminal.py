"""Terminal output of every command-line program (the CLI and the scripts).

Two rich consoles (results on stdout, progress and errors on stderr) and the one
translation of library input errors into a red line and exit status 2.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any

import typer
from rich.console import Console

from worlds.errors import InputError

# Piped output (a file, another program) is not cut at 80 columns: tables keep their width.
PIPED_WIDTH = 250


def _console(stderr: bool) -> Console:
    stream = sys.stderr if stderr else sys.stdout
    width = None if stream.isatty() else PIPED_WIDTH
    return Console(stderr=stderr, width=width, soft_wrap=stderr)


console = _console(stderr=False)
err_console = _console(stderr=True)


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
