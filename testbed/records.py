"""Small helpers shared by the stage configurations and result records."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields
from typing import Any, TypeVar

from worlds.errors import InputError

T = TypeVar("T")


def config_from_dict(cls: type[T], values: Any, section: str) -> T:
    """Build a frozen-dataclass config from a mapping (a YAML section).

    Missing keys keep their defaults; an unknown key fails with its dotted name, so a typo
    in a YAML file is reported instead of silently ignored.

    Args:
        cls: The config dataclass.
        values: The mapping read from YAML.
        section: The section's name, the prefix of error fields (``mcl``, ``lidar``...).
    """
    if not isinstance(values, Mapping):
        raise InputError(f"must be a mapping, got {values!r}", field=section)
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    for key in values:
        if key not in known:
            raise InputError(
                f"unknown {section} parameter {key!r}",
                field=f"{section}.{key}",
                hint=f"known parameters: {', '.join(sorted(known))}",
            )
    return cls(**dict(values))
