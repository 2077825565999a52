"""The sweep spec: a base comparison and the fields to vary, read and checked up front.

A sweep is a base :class:`~testbed.studies.compare.CompareConfig` (anything
``testbed compare`` takes) plus ``grid`` (the cartesian product of the listed values of
dotted fields) and optional ``zip`` (fields varied together, value ``i`` of each in point
``i``; crossed with the grid)::

    name: risk-weight
    base: {world: warehouse, pairs: [0, 1], seeds: 3}
    grid:
      planner.weight: [0, 0.5, 1, 2, 4, 8]
      lidar.max_range_m: [6, 12]

:func:`load_sweep` validates everything a run would reject before anything runs or is
written: the document's keys and types, every grid and zip value against the comparison
spec (errors name ``grid.<dotted field>``), and every point's world and pairs.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import field_validator

from testbed.experiments import cache
from testbed.studies.compare import CompareConfig, comparison_pairs
from worlds.config import from_mapping, stage
from worlds.errors import InputError
from worlds.world import read_yaml


@stage("")
class SweepConfig:
    """A sweep: a base comparison and the values of the fields to vary.

    Args:
        name: The sweep's name in the results database (letters, digits, ``-_.``);
            default: the spec file's name without its suffix.
        base: The comparison every point starts from.
        grid: ``{dotted.field: [values]}``; the points are every combination.
        zip: ``{dotted.field: [values]}`` of one length; point ``i`` takes value ``i`` of
            each, crossed with the grid.
    """

    name: str | None = None
    base: CompareConfig = dataclasses.field(default_factory=CompareConfig)
    grid: dict[str, tuple[Any, ...]] = dataclasses.field(default_factory=dict)
    zip: dict[str, tuple[Any, ...]] = dataclasses.field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _safe_name(cls, value: str | None) -> str | None:
        if value is not None and not all(ch.isalnum() or ch in "-_." for ch in value):
            raise ValueError("use letters, digits and -_. only")
        if value == "":
            raise ValueError("must not be empty")
        return value


@dataclass(frozen=True)
class SweepPoint:
    """One combination of the swept values and the comparison it makes.

    Args:
        index: Position in the sweep (grid order, last field fastest).
        values: ``{dotted.field: value}`` of this point, as the spec gave them.
        config: The resolved comparison.
    """

    index: int
    values: dict[str, Any]
    config: CompareConfig


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: its spec and its points."""

    config: SweepConfig
    points: tuple[SweepPoint, ...]

    @property
    def name(self) -> str:
        return str(self.config.name)

    @property
    def fields(self) -> tuple[str, ...]:
        """The swept dotted fields, grid first, then zip."""
        return (*self.config.grid, *self.config.zip)


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep spec YAML file (see the module docstring).

    Raises:
        InputError: A missing file, an unknown key or field, a wrong type or value, an
            empty grid, zip lists of different lengths, an unknown world or a pair out
            of range, naming the file and the dotted field.
    """
    doc = read_yaml(path)
    return sweep_from_mapping({} if doc is None else doc, source=path)


def sweep_from_mapping(values: Any, source: str | Path | None = None) -> Sweep:
    """A validated :class:`Sweep` from a mapping (a YAML document); see :func:`load_sweep`."""
    if not isinstance(values, Mapping):
        raise InputError(f"must be a mapping, got {values!r}", source=source)
    # Grid and zip keys are dotted field names, not nested keys: validated as they are.
    varied = {k: values.get(k) or {} for k in ("grid", "zip")}
    config = from_mapping(
        SweepConfig, {k: v for k, v in values.items() if k not in varied}, source=source
    )
    if config.name is None:
        if source is None:
            raise InputError("a sweep needs a name", field="name")
        config = dataclasses.replace(config, name=Path(source).stem)
    try:
        config = dataclasses.replace(config, **varied)
        return Sweep(config, _points(config))
    except InputError as exc:
        raise exc.within(source) if source is not None else exc from None


def _points(config: SweepConfig) -> tuple[SweepPoint, ...]:
    if not config.grid and not config.zip:
        raise InputError("nothing to sweep", field="grid", hint="list values of a dotted field")
    both = set(config.grid) & set(config.zip)
    if both:
        raise InputError("a field in both grid and zip", field=f"zip.{sorted(both)[0]}")
    for section, fields in (("grid", config.grid), ("zip", config.zip)):
        for name, values in fields.items():
            if not values:
                raise InputError("no values", field=f"{section}.{name}", hint="list one or more")
            for value in values:
                _checked(config.base, {name: value}, f"{section}.{name}")
    lengths = {len(v) for v in config.zip.values()}
    if len(lengths) > 1:
        raise InputError("zip lists differ in length", field="zip", hint="give each as many")
    grid_names = list(config.grid)
    zipped = list(zip(*config.zip.values(), strict=True)) if config.zip else [()]
    points = []
    for combo in itertools.product(*config.grid.values()):
        for row in zipped:
            values = {
                **dict(zip(grid_names, combo, strict=True)),
                **dict(zip(config.zip, row, strict=True)),
            }
            point = _checked(config.base, values, "grid")
            _check_world(point, config)
            points.append(SweepPoint(len(points), values, point))
    return tuple(points)


def _checked(base: CompareConfig, values: dict[str, Any], field: str) -> CompareConfig:
    """``base`` with the dotted ``values``, or an InputError naming ``field``."""
    try:
        return from_mapping(CompareConfig, values, base=base)
    except InputError as exc:
        raise InputError(exc.problem, field=field, hint=exc.hint) from None


def _check_world(point: CompareConfig, config: SweepConfig) -> None:
    """The point's world exists and holds its pairs; errors name where the value came from."""
    try:
        world = cache.world(point.world)
        comparison_pairs(point, world, cache.grid(point.world, point.grid_resolution_m))
    except InputError as exc:
        if exc.source is not None:  # a problem inside the world's own file
            raise
        name = exc.field or "world"
        section = "grid" if name in config.grid else "zip" if name in config.zip else "base"
        raise InputError(exc.problem, field=f"{section}.{name}", hint=exc.hint) from None
