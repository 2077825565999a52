"""Regression tests on localisation error: fixed scenarios with recorded error bounds.

A bounds file (YAML, versioned with the code) lists scenarios, each a partial
:class:`~testbed.experiments.spec.ExperimentConfig` (world, route, seed, noise...) with the APE
rmse and max it gave when it was recorded. A scenario passes while each metric stays
within ``recorded * (1 + relative) + absolute_m``; runs are deterministic, so the
tolerance only absorbs differences between platforms and library versions, and a real
regression of the localiser shows up as a failure. ``testbed regress`` prints the table;
``testbed regress --update`` re-records the bounds on purpose::

    tolerance: {relative: 0.25, absolute_m: 0.01}
    scenarios:
      warehouse-tour:
        config: {world: warehouse, seed: 0}
        ape_rmse_m: 0.038
        ape_max_m: 0.125
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from worlds.config import from_mapping
from worlds.errors import InputError
from worlds.world import read_yaml

# The metrics a scenario records, fields of RunSummary.
METRICS = ("ape_rmse_m", "ape_max_m")

# The bounds file shipped with the tests.
DEFAULT_BOUNDS = Path(__file__).resolve().parents[2] / "tests" / "regression" / "bounds.yaml"


class _Tolerance(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    relative: float = Field(0.25, ge=0.0)
    absolute_m: float = Field(0.01, ge=0.0)


class _Scenario(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    config: dict[str, Any]
    ape_rmse_m: float | None = Field(None, ge=0.0)
    ape_max_m: float | None = Field(None, ge=0.0)


class _BoundsFile(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    tolerance: _Tolerance = Field(default_factory=_Tolerance)
    scenarios: dict[str, _Scenario]


@dataclass(frozen=True)
class Scenario:
    """One fixed run and its recorded bounds (``None``: not recorded yet)."""

    name: str
    config: ExperimentConfig
    config_dict: dict[str, Any]
    recorded: dict[str, float | None]


@dataclass(frozen=True)
class Bounds:
    """A parsed bounds file."""

    path: Path
    relative: float
    absolute_m: float
    scenarios: tuple[Scenario, ...]

    def limit(self, recorded: float) -> float:
        """The largest value that still passes for a recorded one."""
        return recorded * (1.0 + self.relative) + self.absolute_m


@dataclass(frozen=True)
class Check:
    """A scenario's measured metrics against its bounds."""

    scenario: Scenario
    measured: dict[str, float]
    limits: dict[str, float | None]
    outcome: str

    @property
    def passed(self) -> bool:
        """Reached the goal and every recorded metric within its limit."""
        return self.outcome == "reached" and all(
            limit is not None and self.measured[m] <= limit for m, limit in self.limits.items()
        )


def load_bounds(path: str | Path = DEFAULT_BOUNDS) -> Bounds:
    """Read a bounds file; errors name the file and the field.

    Raises:
        InputError: Missing file, bad YAML, unknown keys, or a scenario config that
            the experiment spec rejects.
    """
    path = Path(path)
    try:
        doc = _BoundsFile.model_validate(read_yaml(path))
    except ValidationError as exc:
        raise InputError.from_validation(exc, path, show_input=False) from None
    scenarios = []
    for name, s in doc.scenarios.items():
        try:
            config = from_mapping(ExperimentConfig, s.config)
        except InputError as exc:
            field = f"scenarios.{name}.config" + (f".{exc.field}" if exc.field else "")
            raise InputError(exc.problem, source=path, field=field, hint=exc.hint) from None
        recorded = {m: getattr(s, m) for m in METRICS}
        scenarios.append(Scenario(name, config, s.config, recorded))
    return Bounds(path, doc.tolerance.relative, doc.tolerance.absolute_m, tuple(scenarios))


def check_scenario(bounds: Bounds, scenario: Scenario) -> Check:
    """Run one scenario and compare its metrics with the recorded bounds."""
    summary = run_experiment(scenario.config).summary()
    measured = {m: float(getattr(summary, m)) for m in METRICS}
    limits = {m: None if (r := scenario.recorded[m]) is None else bounds.limit(r) for m in METRICS}
    return Check(scenario, measured, limits, summary.outcome)


def run_regression(
    bounds: Bounds,
    names: list[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[Check]:
    """Check the named scenarios (all by default), in file order.

    Raises:
        InputError: A name that is not in the file.
    """
    known = {s.name for s in bounds.scenarios}
    for name in names or []:
        if name not in known:
            raise InputError(
                f"unknown scenario {name!r}",
                source=bounds.path,
                hint=f"known: {', '.join(sorted(known))}",
            )
    checks = []
    for s in bounds.scenarios:
        if names and s.name not in names:
            continue
        if progress is not None:
            progress(s.name)
        checks.append(check_scenario(bounds, s))
    return checks


def write_bounds(bounds: Bounds, checks: list[Check]) -> Path:
    """Rewrite the bounds file with the measured metrics of ``checks`` as the new record.

    Scenarios without a check keep their record; key order and configs are kept.
    """
    measured = {c.scenario.name: c.measured for c in checks}
    doc: dict[str, Any] = {
        "tolerance": {"relative": bounds.relative, "absolute_m": bounds.absolute_m},
        "scenarios": {},
    }
    for s in bounds.scenarios:
        values = measured.get(s.name, s.recorded)
        doc["scenarios"][s.name] = {
            "config": s.config_dict,
            **{m: None if values[m] is None else _rounded_up(values[m]) for m in METRICS},
        }
    header = (
        "# Localisation-error regression bounds; see testbed/regression.py.\n"
        "# Recorded by `testbed regress --update`; edit scenarios by hand, then re-record.\n"
    )
    bounds.path.write_text(
        header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
    )
    return bounds.path


def _rounded_up(value: float) -> float:
    """A metric recorded to the millimetre, rounded up so the record itself passes."""
    return math.ceil(value * 1000.0) / 1000.0
