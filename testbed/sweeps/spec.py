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

or, instead of ``grid`` and ``zip``, ``search``: the same dotted fields with ranges (or
choices), searched by Optuna's TPE sampler for the point that minimises (or maximises) an
objective over its runs' metrics (:mod:`~testbed.sweeps.search`)::

    search:
      fields:
        planner.weight: {low: 0, high: 8}
      objective: {metric: ape_rmse_m, direction: minimize, length_price: 0.5}
      trials: 8
      seed: 0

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

from pydantic import field_validator, model_validator

from testbed.experiments import cache
from testbed.studies.compare import CompareConfig, comparison_pairs
from testbed.studies.compare_stats import PLANNER_KINDS
from testbed.sweeps.db import METRIC_NAMES
from worlds.config import from_mapping, stage
from worlds.errors import InputError
from worlds.world import read_yaml

DIRECTIONS = ("minimize", "maximize")
PARAM_TYPES = ("float", "int")


@stage("search.fields")
class SearchRange:
    """The values a searched field may take: ``low``..``high`` or one of ``choices``.

    Args:
        low, high: The range's ends (both included).
        type: ``float`` or ``int``.
        log: Sample on a log scale (``low`` > 0).
        step: Only multiples of ``step`` above ``low``.
        choices: A list of values instead of a range.
    """

    low: float | None = None
    high: float | None = None
    type: str = "float"
    log: bool = False
    step: float | None = None
    choices: tuple[Any, ...] | None = None

    @model_validator(mode="after")
    def _one_kind(self) -> SearchRange:
        if self.type not in PARAM_TYPES:
            raise ValueError(f"type must be one of {', '.join(PARAM_TYPES)}")
        if self.choices is not None:
            if not self.choices or self.low is not None or self.high is not None:
                raise ValueError("give either choices (one or more) or low and high")
            return self
        if self.low is None or self.high is None or self.low > self.high:
            raise ValueError("give low <= high, or choices")
        if self.log and self.low <= 0:
            raise ValueError("a log range needs low > 0")
        return self


@stage("search.objective")
class Objective:
    """What a search optimises: a metric of the runs, averaged over a point's runs of one
    planner, plus a price per unit of path-length overhead over the shortest paths.

    Args:
        metric: A column of the runs table (``ape_rmse_m``, ``collisions``, ...).
        direction: ``minimize`` or ``maximize``.
        planner: Whose runs: ``risk_aware`` or ``shortest``.
        length_price: Added per unit of length overhead (mean over pairs of the planner's
            path length over the shortest path's, minus one), in the metric's units.
    """

    metric: str = "ape_rmse_m"
    direction: str = "minimize"
    planner: str = "risk_aware"
    length_price: float = 0.0

    @field_validator("direction")
    @classmethod
    def _direction(cls, value: str) -> str:
        if value not in DIRECTIONS:
            raise ValueError(f"must be one of {', '.join(DIRECTIONS)}")
        return value


@stage("search")
class SearchSpec:
    """A search: Optuna's TPE sampler over ``fields``, ``trials`` points, one at a time.

    Args:
        fields: ``{dotted.field: range}``.
        objective: What to optimise.
        trials: Points to try (a rerun goes on until this many are done).
        seed: The sampler's seed; trial ``n`` is drawn with ``seed + n``.
        startup_trials: Trials drawn at random before TPE models the results.
    """

    fields: dict[str, SearchRange] = dataclasses.field(default_factory=dict)
    objective: Objective = dataclasses.field(default_factory=Objective)
    trials: int = 8
    seed: int = 0
    startup_trials: int = 4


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
        search: A search instead of a grid (see the module docstring).
    """

    name: str | None = None
    base: CompareConfig = dataclasses.field(default_factory=CompareConfig)
    grid: dict[str, tuple[Any, ...]] = dataclasses.field(default_factory=dict)
    zip: dict[str, tuple[Any, ...]] = dataclasses.field(default_factory=dict)
    search: SearchSpec | None = None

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
        """The swept dotted fields, grid first, then zip; or the searched ones."""
        if self.config.search is not None:
            return tuple(self.config.search.fields)
        return (*self.config.grid, *self.config.zip)

    def point(self, index: int, values: dict[str, Any]) -> SweepPoint:
        """The point of ``values`` of the swept or searched fields (checked as a grid's)."""
        config = _checked(self.config.base, values, "search" if self.config.search else "grid")
        _check_world(config, self.config)
        return SweepPoint(index, values, config)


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
    # Grid, zip and search field keys are dotted field names, not nested keys: validated
    # as they are.
    varied = {k: values.get(k) or {} for k in ("grid", "zip")}
    doc = {k: v for k, v in values.items() if k not in varied}
    search = doc.get("search")
    ranges = search.get("fields") if isinstance(search, Mapping) else None
    if ranges is not None:
        doc["search"] = {**search, "fields": {}}
    config = from_mapping(SweepConfig, doc, source=source)
    if config.search is not None and ranges is not None:
        fields = _ranges(ranges, source)
        config = dataclasses.replace(
            config, search=dataclasses.replace(config.search, fields=fields)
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


def _ranges(ranges: Any, source: str | Path | None) -> dict[str, SearchRange]:
    """``search.fields``: each dotted field's :class:`SearchRange`."""
    if not isinstance(ranges, Mapping):
        raise InputError(f"must be a mapping, got {ranges!r}", source=source, field="search.fields")
    out = {}
    for name, value in ranges.items():
        try:
            if not isinstance(value, Mapping):
                raise InputError(f"must be a mapping, got {value!r}", hint="low and high")
            out[str(name)] = SearchRange(**value)
        except InputError as exc:  # name the dotted field, and the range's key if any
            key = (exc.field or "").removeprefix("search.fields").lstrip(".")
            field = f"search.fields.{name}" + (f".{key}" if key else "")
            raise InputError(exc.problem, source=source, field=field, hint=exc.hint) from None
    return out


def _points(config: SweepConfig) -> tuple[SweepPoint, ...]:
    """The grid's points; none for a search (its trials make them as it goes)."""
    if config.search is not None:
        if config.grid or config.zip:
            raise InputError("a sweep has a grid or a search, not both", field="search")
        _check_search(config.base, config.search)
        return ()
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


def _check_search(base: CompareConfig, search: SearchSpec) -> None:
    """Every searched field takes its range's ends (or each choice); the objective names a
    metric and a planner."""
    if not search.fields:
        raise InputError("nothing to search", field="search.fields", hint="give a range")
    for name, spec in search.fields.items():
        ends = spec.choices if spec.choices is not None else (spec.low, spec.high)
        for value in ends:
            cast = int(value) if spec.type == "int" and spec.choices is None else value
            _checked(base, {name: cast}, f"search.fields.{name}")
    if search.objective.metric not in METRIC_NAMES:
        raise InputError(
            f"unknown metric {search.objective.metric!r}",
            field="search.objective.metric",
            hint="a column of the runs table, such as ape_rmse_m",
        )
    if search.objective.planner not in PLANNER_KINDS:
        raise InputError(
            f"unknown planner {search.objective.planner!r}",
            field="search.objective.planner",
            hint=" or ".join(PLANNER_KINDS),
        )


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
