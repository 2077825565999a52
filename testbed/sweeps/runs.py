"""The unit of work of a sweep: one run (:class:`Run`), what it sends back (:class:`RunRecord`).

A run is one drive of a comparison: (point's config, pair, planner, seed). Its results
are a pure function of its resolved config and seed (:func:`execute`: world, grid, cost
map and path from the process's :mod:`~testbed.experiments.cache`, then
:func:`~testbed.studies.compare.drive`, the comparison's own run), so the serial
loop, a local process pool and Ray tasks give the same numbers, whatever the number of
workers. A run is keyed by a hash of that config and seed (:func:`run_key`); a shortest
path is planned with weight 0 whatever the point's ``planner.weight``, so its runs are
keyed (and driven) once for every weight.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from testbed.experiments import cache
from testbed.experiments.places import StartGoal
from testbed.experiments.spec import experiment_part
from testbed.studies.compare import CompareConfig, comparison_pairs, drive, plan_pair
from testbed.studies.compare_stats import PLANNER_KINDS
from testbed.sweeps import db
from worlds.config import to_plain


@dataclass(frozen=True)
class Run:
    """One drive to do: a point's comparison, one of its pairs, a planner and a seed.

    Args:
        key: :func:`run_key` of the resolved run config.
        config: The point's comparison.
        pair: The resolved start/goal pair.
        pair_name: ``start->goal``.
        planner: ``shortest`` or ``risk_aware``.
        seed: The run's seed.
        weight: The risk weight its path is planned with (0 for ``shortest``).
        resolved: The resolved run config (YAML types): the experiment spec the drive
            runs with, but for its planned path, and the pair's waypoint names.
    """

    key: str
    config: CompareConfig
    pair: StartGoal
    pair_name: str
    planner: str
    seed: int
    weight: float
    resolved: dict[str, Any]

    @property
    def path_key(self) -> str:
        """:func:`run_key` of what plans the run's path: its resolved config but the seed."""
        plan_inputs = {k: v for k, v in self.resolved["experiment"].items() if k != "seed"}
        return run_key({**self.resolved, "experiment": plan_inputs})


@dataclass(frozen=True)
class RunRecord:
    """What a worker sends back: the run's metrics or its error, and when and where."""

    key: str
    status: str
    metrics: dict[str, Any]
    error: str | None
    started_at: str
    wall_s: float
    host: str


def run_key(resolved: dict[str, Any]) -> str:
    """A run's key: SHA-256 of its resolved config (canonical JSON), 16 hex digits."""
    text = json.dumps(resolved, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def runs_of(config: CompareConfig) -> Iterator[Run]:
    """Every run of a comparison, in its order: pairs, then planners, then seeds.

    Raises:
        InputError: An unknown world, or pairs it does not have.
    """
    world = cache.world(config.world)
    grid = cache.grid(config.world, config.grid_resolution_m)
    for pair in comparison_pairs(config, world, grid):
        ends = [pair.start.tolist(), pair.goal.tolist()]
        for kind in PLANNER_KINDS:
            weight = 0.0 if kind == "shortest" else config.planner.weight
            planner = dataclasses.replace(config.planner, weight=weight)
            for seed in range(config.seeds):
                part = experiment_part(config, seed=seed, planner=planner)
                resolved = {"experiment": to_plain(part), "pair": [pair.name, *ends]}
                yield Run(run_key(resolved), config, pair, pair.name, kind, seed, weight, resolved)


def execute(run: Run, cache_dir: str | Path | None = None) -> RunRecord:
    """Do one run (in any process) and return its metrics, or the error it raised.

    Args:
        run: The run.
        cache_dir: Alignability-map cache folder (``None``: the user cache).
    """
    started = now()
    t0 = time.perf_counter()
    try:
        config = run.config
        world = cache.world(config.world)
        grid = cache.grid(config.world, config.grid_resolution_m)
        plans = plan_pair(config, run.pair, cache_dir)
        done = drive(config, plans, run.planner, run.seed, world, grid)
        metrics = {
            **dataclasses.asdict(done.result.summary()),
            **dataclasses.asdict(done.row(plans)),
        }
        status, error = "done", None
    except Exception as exc:  # a failed run is recorded with its error, the sweep goes on
        metrics, status, error = {}, "failed", f"{type(exc).__name__}: {exc}"
    return RunRecord(
        run.key,
        status,
        {name: metrics.get(name) for name in db.METRIC_NAMES},
        error,
        started,
        time.perf_counter() - t0,
        socket.gethostname(),
    )


def execute_batch(runs: list[Run], cache_dir: str | Path | None = None) -> list[RunRecord]:
    """:func:`execute` for a batch of runs, in one process, in order."""
    return [execute(run, cache_dir) for run in runs]


def lost(run: Run, attempts: int) -> RunRecord:
    """The record of a run whose worker (process or node) died at every attempt."""
    reason = f"WorkerDied: its worker died {attempts} times (killed, out of memory, node lost)"
    metrics = dict.fromkeys(db.METRIC_NAMES)
    return RunRecord(run.key, "failed", metrics, reason, now(), 0.0, socket.gethostname())


def now() -> str:
    """The time now, ISO 8601 in UTC, to the second."""
    return datetime.now(UTC).isoformat(timespec="seconds")
