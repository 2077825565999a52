"""Statistical regression tests on localisation error: fixed scenarios, K seeds, recorded bounds.

A bounds file (YAML, versioned with the code) lists scenarios, each a partial
:class:`~testbed.experiments.spec.ExperimentConfig` (world, route, noise, ...). A scenario
runs ``seeds`` times (default 5), with the run seeds ``seed, seed + 1, ...`` from its
config's seed, and each localiser it was recorded for keeps, over those runs, the median,
90th percentile and worst value of the APE rmse and max (m) and the failure rate (a run
fails when it does not reach the goal or its APE max exceeds ``failure_m``)::

    seeds: 5
    failure_m: 1.0
    tolerance: {relative: 0.25, absolute_m: 0.01, failure_rate: 0.2}
    scenarios:
      warehouse-tour:
        config: {world: warehouse, seed: 0}
        recorded:
          mcl:
            ape_rmse_m: {median: 0.039, p90: 0.041, worst: 0.042}
            ape_max_m: {median: 0.13, p90: 0.15, worst: 0.16}
            failure_rate: 0.0

A check flags a regression only when a new median exceeds ``recorded_median * (1 +
relative) + absolute_m``, or the failure rate exceeds the recorded one by more than
``tolerance.failure_rate``: one chaotic seed moves a median of five little, where it moved a
single-seed bound a lot. Every check also reports a percentile-bootstrap 95 % interval of
the new median (:func:`bootstrap_median_interval`). Runs are deterministic per seed
whatever the worker count; ``testbed regress --update`` re-records on purpose, and
:func:`testbed.studies.regression_junit.write_junit` writes the checks as JUnit XML for a CI
server. Scenarios can also replay recorded robot data (:mod:`testbed.studies.regression_data`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.registry import check_localiser_name
from testbed.studies.regression_data import (
    APE_METRICS,
    ReplayJob,
    ReplaySource,
    resolve_source,
    run_replay,
)
from worlds.config import from_mapping
from worlds.errors import InputError
from worlds.world import read_yaml

# The metrics a simulated scenario records, fields of RunSummary (m).
METRICS = APE_METRICS
# A run's outcomes that are not failures: a drive's and a replay's.
SUCCESS = ("reached", "tracked")
# The measured values a run fails by when one exceeds the bounds file's failure_m (m).
MAX_ERRORS = ("ape_max_m", "relations_trans_max_m")
# The statistics recorded of each metric over a scenario's seeds.
STATISTICS = ("median", "p90", "worst")

# The bounds file shipped with the tests.
DEFAULT_BOUNDS = Path(__file__).resolve().parents[2] / "tests" / "regression" / "bounds.yaml"

# Bootstrap of the median: resamples and the interval's coverage; a fixed seed, so the
# interval printed for the same runs is the same.
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_COVERAGE = 0.95
BOOTSTRAP_SEED = 0


class _Tolerance(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    relative: float = Field(0.25, ge=0.0)
    absolute_m: float = Field(0.01, ge=0.0)
    failure_rate: float = Field(0.2, ge=0.0, le=1.0)


class _Stats(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    median: float = Field(ge=0.0)
    p90: float = Field(ge=0.0)
    worst: float = Field(ge=0.0)


class _Record(BaseModel):
    model_config = ConfigDict(extra="allow", allow_inf_nan=False)
    failure_rate: float = Field(ge=0.0, le=1.0)


class _Scenario(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    config: dict[str, Any]
    replay: ReplaySource | None = None
    recorded: dict[str, _Record] = Field(default_factory=dict)


class _BoundsFile(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    seeds: int = Field(5, ge=1)
    failure_m: float = Field(1.0, gt=0.0)
    tolerance: _Tolerance = Field(default_factory=_Tolerance)
    scenarios: dict[str, _Scenario]


@dataclass(frozen=True)
class Record:
    """What a localiser gave on a scenario over its seeds.

    Args:
        stats: ``{metric: {statistic: value}}`` for :data:`METRICS` and :data:`STATISTICS` (m).
        failure_rate: Share of the seeds whose run failed.
    """

    stats: dict[str, dict[str, float]]
    failure_rate: float

    def plain(self) -> dict[str, Any]:
        """As the bounds file holds it (metrics rounded up to the millimetre)."""
        return {
            **{m: {s: _rounded_up(v) for s, v in st.items()} for m, st in self.stats.items()},
            "failure_rate": round(self.failure_rate, 6),
        }


@dataclass(frozen=True)
class Scenario:
    """One fixed run, driven (or with ``replay``, recorded data replayed) with ``seeds``
    run seeds, and its records by localiser name."""

    name: str
    config: ExperimentConfig
    config_dict: dict[str, Any]
    recorded: dict[str, Record]
    replay: ReplayJob | None = None
    replay_dict: dict[str, Any] | None = None

    @property
    def metrics(self) -> tuple[str, ...]:
        """What its runs record: the APE, or a replay's (:mod:`regression_data`)."""
        return METRICS if self.replay is None else self.replay.metrics

    def seed_configs(self, seeds: int, localiser: str) -> list[ExperimentConfig]:
        """The scenario's runs: ``localiser`` on seeds ``seed .. seed + seeds - 1`` (the
        scenario's ``localiser.options`` only go to the localiser they were written for)."""
        own = self.config.localiser
        spec = replace(own, name=localiser, options=own.options if localiser == own.name else {})
        return [
            replace(self.config, seed=self.config.seed + k, localiser=spec) for k in range(seeds)
        ]


@dataclass(frozen=True)
class Bounds:
    """A parsed bounds file."""

    path: Path
    seeds: int
    failure_m: float
    relative: float
    absolute_m: float
    failure_tolerance: float
    scenarios: tuple[Scenario, ...]

    def limit(self, recorded: float) -> float:
        """The largest median that still passes for a recorded one (m)."""
        return recorded * (1.0 + self.relative) + self.absolute_m

    def localisers(self) -> list[str]:
        """Every localiser some scenario has a record for, in file order."""
        names: dict[str, None] = {}
        for s in self.scenarios:
            names.update(dict.fromkeys(s.recorded))
        return list(names)


@dataclass(frozen=True)
class Run:
    """One seed's result: its metrics (m), outcome and wall-clock time (s)."""

    seed: int
    measured: dict[str, float]
    outcome: str
    wall_s: float


@dataclass(frozen=True)
class Check:
    """A localiser's runs of a scenario against its record (``None``: not recorded).

    Args:
        scenario: The scenario.
        localiser: The localiser's name or import string.
        runs: One per seed.
        measured: This check's own :class:`Record` of the runs.
        intervals: ``{metric: (low, high)}`` bootstrap interval of the median (m).
        limits: ``{metric: largest passing median}`` (m); ``None`` when unrecorded.
        failure_limit: Largest passing failure rate; ``None`` when unrecorded.
    """

    scenario: Scenario
    localiser: str
    runs: tuple[Run, ...]
    measured: Record
    intervals: dict[str, tuple[float, float]]
    limits: dict[str, float] | None
    failure_limit: float | None

    @property
    def recorded(self) -> bool:
        return self.limits is not None

    @property
    def regressions(self) -> list[str]:
        """What exceeds its bound, in words (empty when the check passes)."""
        if self.limits is None or self.failure_limit is None:
            return ["not recorded (testbed regress --update records it)"]
        found = [
            f"median {m} {self.measured.stats[m]['median']:.3f} m > bound {limit:.3f} m"
            for m, limit in self.limits.items()
            if self.measured.stats[m]["median"] > limit
        ]
        if self.measured.failure_rate > self.failure_limit + 1e-9:
            found.append(
                f"failure rate {self.measured.failure_rate:.2f} > bound {self.failure_limit:.2f}"
            )
        return found

    @property
    def passed(self) -> bool:
        return not self.regressions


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
        job = (
            None if s.replay is None else resolve_source(s.replay, path, f"scenarios.{name}.replay")
        )
        metrics = METRICS if job is None else job.metrics
        recorded = {
            loc: Record(
                _record_stats(r, metrics, path, f"scenarios.{name}.recorded.{loc}"), r.failure_rate
            )
            for loc, r in s.recorded.items()
        }
        replay_dict = None if s.replay is None else s.replay.model_dump(exclude_none=True)
        scenarios.append(Scenario(name, config, s.config, recorded, job, replay_dict))
    tol = doc.tolerance
    return Bounds(
        path,
        doc.seeds,
        doc.failure_m,
        tol.relative,
        tol.absolute_m,
        tol.failure_rate,
        tuple(scenarios),
    )


def _record_stats(
    record: _Record, metrics: tuple[str, ...], path: Path, field: str
) -> dict[str, dict[str, float]]:
    """A record's statistics of exactly the scenario's ``metrics``."""
    extra = dict(record.model_extra or {})
    if set(extra) != set(metrics):
        raise InputError(
            f"records {sorted(extra)}, not this scenario's metrics {list(metrics)}",
            source=path,
            field=field,
            hint="re-record it: testbed regress --update",
        )
    try:
        return {m: _Stats.model_validate(extra[m]).model_dump() for m in metrics}
    except ValidationError as exc:
        raise InputError.from_validation(exc, path, show_input=False, prefix=field) from None


def summarise(
    runs: list[Run] | tuple[Run, ...], failure_m: float, metrics: tuple[str, ...] = METRICS
) -> Record:
    """The median, 90th percentile and worst of each metric, and the failure rate."""
    stats = {}
    for m in metrics:
        v = np.array([r.measured[m] for r in runs])
        stats[m] = {
            "median": float(np.median(v)),
            "p90": float(np.percentile(v, 90.0)),
            "worst": float(v.max()),
        }
    failures = [failed(r, failure_m) for r in runs]
    return Record(stats, float(np.mean(failures)))


def failed(run: Run, failure_m: float) -> bool:
    """A run fails when it does not reach the goal (a replay: when it loses the map) or its
    largest error (the APE max, or a replay's largest relation error) exceeds ``failure_m``."""
    worst = max(run.measured.get(m, 0.0) for m in MAX_ERRORS)
    return run.outcome not in SUCCESS or worst > failure_m


def bootstrap_median_interval(values: Any, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile-bootstrap interval (:data:`BOOTSTRAP_COVERAGE`) of the median of ``values``.

    With five seeds it is wide and coarse (it can only take values of the sample): it says
    how much a median of five can move, which is what a bound's tolerance must absorb.
    """
    v = np.asarray(values, dtype=float)
    rng = np.random.default_rng(seed)
    medians = np.median(v[rng.integers(len(v), size=(BOOTSTRAP_RESAMPLES, len(v)))], axis=1)
    tail = 50.0 * (1.0 - BOOTSTRAP_COVERAGE)
    low, high = np.percentile(medians, [tail, 100.0 - tail])
    return float(low), float(high)


def _run_one(job: tuple[ExperimentConfig, ReplayJob | None]) -> Run:
    """One seed of a scenario, driven or replayed (a module function, so a process pool
    can run it)."""
    config, source = job
    t0 = time.perf_counter()
    if source is not None:
        measured, outcome = run_replay(config, source)
        return Run(config.seed, measured, outcome, time.perf_counter() - t0)
    summary = run_experiment(config).summary()
    return Run(
        config.seed,
        {m: float(getattr(summary, m)) for m in METRICS},
        summary.outcome,
        time.perf_counter() - t0,
    )


def run_regression(
    bounds: Bounds,
    names: list[str] | None = None,
    localisers: list[str] | None = None,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> list[Check]:
    """Run the named scenarios (all by default) with each localiser, every seed.

    Args:
        bounds: The bounds file.
        names: Scenarios to run; all in file order by default.
        localisers: Names or import strings; by default every localiser the file has a
            record for (``mcl`` when it has none).
        workers: Processes running seeds in parallel (1: in this process). Each run
            depends on its seed only, so the results do not depend on this.
        progress: Called with ``"scenario / localiser seed k"`` as each run finishes.

    Raises:
        InputError: A scenario name that is not in the file, or an unknown localiser.
    """
    known = {s.name for s in bounds.scenarios}
    for name in names or []:
        if name not in known:
            raise InputError(
                f"unknown scenario {name!r}",
                source=bounds.path,
                hint=f"known: {', '.join(sorted(known))}",
            )
    chosen = localisers or bounds.localisers() or ["mcl"]
    for loc in chosen:
        try:
            check_localiser_name(loc)
        except ValueError as exc:
            raise InputError(str(exc), field="--localiser") from None
    jobs = [(s, loc) for s in bounds.scenarios if not names or s.name in names for loc in chosen]
    configs = [(c, s.replay) for s, loc in jobs for c in s.seed_configs(bounds.seeds, loc)]
    labels = [f"{s.name} / {loc}" for s, loc in jobs for _ in range(bounds.seeds)]
    runs = _run_all(configs, workers, progress, labels)
    checks = []
    for i, (s, loc) in enumerate(jobs):
        mine = tuple(runs[i * bounds.seeds : (i + 1) * bounds.seeds])
        checks.append(check_runs(bounds, s, loc, mine))
    return checks


def _run_all(
    configs: list[tuple[ExperimentConfig, ReplayJob | None]],
    workers: int,
    progress: Callable[[str], None] | None,
    labels: list[str],
) -> list[Run]:
    """Every run, in order; in a process pool when ``workers > 1``."""

    def report(k: int) -> None:
        if progress is not None:
            progress(f"{labels[k]} seed {configs[k][0].seed} ({k + 1}/{len(configs)})")

    if workers <= 1:
        runs = []
        for k, config in enumerate(configs):
            runs.append(_run_one(config))
            report(k)
        return runs
    with ProcessPoolExecutor(max_workers=workers) as pool:
        runs = []
        for k, run in enumerate(pool.map(_run_one, configs)):
            runs.append(run)
            report(k)
        return runs


def check_runs(bounds: Bounds, scenario: Scenario, localiser: str, runs: tuple[Run, ...]) -> Check:
    """A localiser's runs of a scenario against the scenario's record for it."""
    measured = summarise(runs, bounds.failure_m, scenario.metrics)
    intervals = {
        m: bootstrap_median_interval([r.measured[m] for r in runs]) for m in scenario.metrics
    }
    record = scenario.recorded.get(localiser)
    if record is None:
        return Check(scenario, localiser, runs, measured, intervals, None, None)
    limits = {m: bounds.limit(record.stats[m]["median"]) for m in scenario.metrics}
    failure_limit = min(1.0, record.failure_rate + bounds.failure_tolerance)
    return Check(scenario, localiser, runs, measured, intervals, limits, failure_limit)


def write_bounds(bounds: Bounds, checks: list[Check]) -> Path:
    """Rewrite the bounds file with the records of ``checks`` (one per scenario and localiser).

    Records without a check are kept; key order and configs are kept.
    """
    new = {(c.scenario.name, c.localiser): c.measured for c in checks}
    doc: dict[str, Any] = {
        "seeds": bounds.seeds,
        "failure_m": bounds.failure_m,
        "tolerance": {
            "relative": bounds.relative,
            "absolute_m": bounds.absolute_m,
            "failure_rate": bounds.failure_tolerance,
        },
        "scenarios": {},
    }
    for s in bounds.scenarios:
        records = dict(s.recorded)
        for (name, loc), record in new.items():
            if name == s.name:
                records[loc] = record
        doc["scenarios"][s.name] = {
            "config": s.config_dict,
            **({} if s.replay_dict is None else {"replay": s.replay_dict}),
            "recorded": {loc: r.plain() for loc, r in records.items()},
        }
    header = (
        "# Localisation-error regression bounds; see testbed/studies/regression.py.\n"
        "# Recorded by `testbed regress --update [--localiser NAME] [--workers N]`;\n"
        "# edit scenarios by hand, then re-record.\n"
    )
    bounds.path.write_text(
        header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
    )
    return bounds.path


def _rounded_up(value: float) -> float:
    """A metric recorded to the millimetre, rounded up so the record itself passes."""
    return math.ceil(value * 1000.0) / 1000.0
