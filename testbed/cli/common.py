"""What every ``testbed`` subcommand shares: options, the world argument, specs, JSON."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from worlds.errors import InputError

S = TypeVar("S")

JsonOption = Annotated[
    bool,
    typer.Option(
        "--json", help="Print the summary as strict JSON on stdout (no tables); for scripts."
    ),
]
ConfigOption = Annotated[
    Path | None,
    typer.Option(
        "--config",
        help="Experiment spec YAML (the layout of config.yaml in any results folder); "
        "the options below override it.",
    ),
]

# What a world argument may be, in every command that takes one.
WORLD_HELP = (
    "A shipped world name, a generator with parameters "
    "('warehouse:aisles=8,aisle_width=2.5,seed=3'), a world YAML or a ROS map YAML."
)
WorldArg = Annotated[str, typer.Argument(help=WORLD_HELP)]
# ``--world`` of the commands that read an experiment spec: unset keeps the spec's world.
WorldOption = Annotated[str | None, typer.Option(help=WORLD_HELP + " Default: warehouse.")]
# ``--localiser`` of the commands that run a localiser: unset keeps the spec's.
LocaliserOption = Annotated[
    str | None,
    typer.Option(
        help="Localiser: mcl, icp_ekf, or a class of your own as module:Class or "
        "file.py:Class (it implements testbed.localisation.protocol). Default: the spec's "
        "localiser.name, mcl."
    ),
]


def safe_name(name: str) -> str:
    """``name`` as a folder name: characters other than letters, digits and ``-_.`` become ``_``."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)


def build_spec(cls: type[S], config_file: Path | None, overrides: Mapping[str, Any]) -> S:
    """A spec from an optional YAML file with the given options on top.

    Args:
        cls: The spec class (a :func:`worlds.config.stage` class).
        config_file: The YAML file, or ``None`` for the defaults.
        overrides: ``{dotted.field: value}``; ``None`` values (options not given) are
            left out.
    """
    from testbed.experiments.spec import load_spec
    from worlds.config import from_mapping

    given = {k: v for k, v in overrides.items() if v is not None}
    if config_file is None:
        return from_mapping(cls, given)
    return load_spec(cls, config_file, given)


def print_json(value: Any) -> None:
    """``value`` as strict JSON on stdout (records, tuples and arrays included)."""
    from worlds.records import dumps

    sys.stdout.write(dumps(value) + "\n")


@contextlib.contextmanager
def attributed_to(config_file: Path | None, options: Mapping[str, Any]) -> Iterator[None]:
    """Name ``config_file`` in input errors raised inside about a field the file set.

    A spec is validated when it is read; some of its values (the world, a route, a pair
    index) can only be checked by the job that uses them. Their errors then point at the
    spec file, unless the value came from a command-line option (a key of ``options``
    whose value is not ``None``).
    """
    given = {k for k, v in options.items() if v is not None}
    try:
        yield
    except InputError as exc:
        from_file = config_file is not None and exc.field is not None and exc.field not in given
        raise (exc.within(config_file) if from_file else exc) from None


def numbers(text: str | None, cast: type, field: str) -> tuple | None:
    """``a,b,c`` as a tuple of ``cast`` values (``None`` stays ``None``).

    Raises:
        InputError: A value ``cast`` refuses (naming ``field``).
    """
    if text is None:
        return None
    try:
        return tuple(cast(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"expected comma-separated numbers, got {text!r}", field=field) from None


def pose_option(text: str | None, option: str) -> list[float] | None:
    """``x,y,yaw`` as three floats, or ``None``."""
    if text is None:
        return None
    try:
        values = numbers(text, float, option) or ()
    except InputError:
        values = ()
    if len(values) != 3:
        raise InputError(f"{text!r} is not x,y,yaw", field=option, hint="e.g. 1.0,2.0,0")
    return list(values)
