"""What every ``testbed`` subcommand shares: consoles, the world argument, error handling."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Annotated, Any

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

WorldArg = Annotated[
    str,
    typer.Argument(
        help="A shipped world name, a generator with parameters "
        "('warehouse:aisles=8,aisle_width=2.5,seed=3'), a world YAML or a ROS map YAML."
    ),
]


def safe_name(name: str) -> str:
    """``name`` as a folder name: characters other than letters, digits and ``-_.`` become ``_``."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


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
