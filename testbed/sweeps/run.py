"""Sweeps: every run of every point of a sweep, on a process pool or Ray, into one database.

A run (:mod:`~testbed.sweeps.runs`) is one drive of a comparison, keyed by a hash of its
resolved config and seed; its numbers depend on those alone, so every backend and worker
count gives the same rows. :func:`run_sweep` registers the sweep's members in the
database (:mod:`~testbed.sweeps.db`), skips the runs already there (``done``, and
``failed`` unless retried), hands the rest to the workers (:mod:`~testbed.sweeps.dispatch`)
and writes each result as it arrives, in one transaction, from this (the coordinating)
process. Killing it loses the runs in flight and nothing else; running it again finishes
the sweep.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from testbed.experiments import cache
from testbed.sweeps import db
from testbed.sweeps.dispatch import Workers, open_workers
from testbed.sweeps.runs import Run, RunRecord, now, runs_of
from testbed.sweeps.spec import Sweep, SweepPoint
from worlds.config import to_plain
from worlds.errors import InputError

BACKENDS = ("local", "ray")

# Progress callback: ``progress(done, failed, total)``, runs already in the database counted.
Progress = Callable[[int, int, int], None]


@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` did.

    Args:
        total: Distinct runs of the sweep.
        skipped: Runs already in the database (not run again).
        done: Runs finished now.
        failed: Runs that failed now (their error is in the database).
        wall_s: Wall-clock time of the dispatch (s).
    """

    total: int
    skipped: int
    done: int
    failed: int
    wall_s: float


def run_sweep(
    sweep: Sweep,
    db_path: str | Path,
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    retry_failed: bool = False,
    cache_dir: str | Path | None = None,
    progress: Progress | None = None,
) -> SweepOutcome:
    """Run every run of a sweep not yet in the database, and write each result there.

    Args:
        sweep: The validated sweep (:func:`~testbed.sweeps.spec.load_sweep`).
        db_path: The SQLite results database (created if missing).
        workers: Processes (local) or CPUs (a local Ray instance); ``None``: every core.
            With ``1`` the local backend runs in this process.
        backend: ``local`` (a process pool) or ``ray``.
        address: A Ray cluster to join (``ray`` only; ``None`` starts a local instance).
        retry_failed: Run the runs that failed before again.
        cache_dir: Alignability-map cache folder (``None``: the user cache).
        progress: Called as ``progress(done, failed, total)`` as runs finish.

    Raises:
        InputError: An unknown backend, a bad worker count, or Ray not installed.
    """
    n_workers = worker_count(backend, workers, address)
    runs, members = _expand(sweep)
    con = db.connect(db_path)
    try:
        db.register_sweep(con, sweep.name, to_plain(sweep.config), sweep.fields, members, now())
        writer = RunWriter(con, runs, retry_failed, progress)
        if len(writer.todo) > 1 and n_workers > 1 and address is None:
            prebuild_cost_maps(writer.todo, cache_dir)
        t0 = time.perf_counter()
        if writer.todo:
            inline = backend == "local" and len(writer.todo) == 1  # no pool for one run
            with open_workers(backend, 1 if inline else n_workers, address, cache_dir) as pool:
                writer.run(pool)
        return writer.outcome(time.perf_counter() - t0)
    finally:
        con.close()


def worker_count(backend: str, workers: int | None, address: str | None) -> int:
    """The checked worker count (``None``: every core).

    Raises:
        InputError: An unknown backend, an address without Ray, fewer than one worker.
    """
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}", field="backend", hint="local or ray")
    if address is not None and backend != "ray":
        raise InputError("an address needs the ray backend", field="address")
    n_workers = len(os.sched_getaffinity(0)) if workers is None else workers
    if n_workers < 1:
        raise InputError(f"need at least one worker, got {n_workers}", field="workers")
    return n_workers


class RunWriter:
    """The runs of a sweep still to do, and the writer of each one's row as it finishes.

    Args:
        con: The open results database.
        runs: The sweep's distinct runs, by key.
        retry_failed: Do the runs that failed before again.
        progress: Called as ``progress(done, failed, total)`` now and as runs finish.
    """

    def __init__(
        self,
        con: sqlite3.Connection,
        runs: dict[str, Run],
        retry_failed: bool = False,
        progress: Progress | None = None,
    ) -> None:
        known = db.statuses(con)
        skip = {"done", "failed"} - ({"failed"} if retry_failed else set())
        self.todo = [r for r in runs.values() if known.get(r.key) not in skip]
        self.skipped = len(runs) - len(self.todo)
        self.done = self.failed = 0
        self._failed_before = 0 if retry_failed else sum(known.get(k) == "failed" for k in runs)
        self._con, self._runs, self._progress = con, runs, progress
        self._version = code_version()
        self._report()

    def run(self, workers: Workers) -> None:
        """Do every run still to do on ``workers``, writing each row as it finishes."""
        workers.run(self.todo, self)

    def __call__(self, record: RunRecord) -> None:
        db.write_run(self._con, _db_row(self._runs[record.key], record, self._version))
        if record.status == "done":
            self.done += 1
        else:
            self.failed += 1
        self._report()

    def outcome(self, wall_s: float) -> SweepOutcome:
        return SweepOutcome(len(self._runs), self.skipped, self.done, self.failed, wall_s)

    def _report(self) -> None:
        if self._progress is not None:
            self._progress(
                self.skipped + self.done + self.failed,
                self._failed_before + self.failed,
                len(self._runs),
            )


def _expand(sweep: Sweep) -> tuple[dict[str, Run], list[db.Member]]:
    """The sweep's distinct runs by key (first occurrence kept), and every member."""
    runs: dict[str, Run] = {}
    members = []
    for point in sweep.points:
        point_runs, point_members = runs_of_point(point)
        for run in point_runs:
            runs.setdefault(run.key, run)
        members += point_members
    return runs, members


def runs_of_point(point: SweepPoint) -> tuple[list[Run], list[db.Member]]:
    """A point's runs (:func:`~testbed.sweeps.runs.runs_of`) and its members, in order."""
    runs = list(runs_of(point.config))
    members = [
        db.Member(point.index, point.values, r.planner, r.pair_name, r.seed, r.key) for r in runs
    ]
    return runs, members


def prebuild_cost_maps(runs: list[Run], cache_dir: str | Path | None) -> None:
    """Build every cost map the runs need here, once, before workers start (each would
    otherwise build the ones it meets first, the same map in several processes at once);
    the workers read them from the disk cache."""
    for config in {
        (
            r.config.world,
            r.config.grid_resolution_m,
            r.config.lidar,
            r.config.costmap.layer,
        ): r.config
        for r in runs
    }.values():
        cache.cost_map(
            config.world, config.grid_resolution_m, config.lidar, config.costmap.layer, cache_dir
        )


def _db_row(run: Run, record: RunRecord, version: str) -> dict[str, Any]:
    """The ``runs`` row of a finished run (NaN metrics as NULL)."""
    metrics = {
        k: None if isinstance(v, float) and math.isnan(v) else v for k, v in record.metrics.items()
    }
    return {
        "key": run.key,
        "world": run.config.world,
        "pair": run.pair_name,
        "seed": run.seed,
        "weight": run.weight,
        "lidar_range_m": run.config.lidar.max_range_m,
        "status": record.status,
        "error": record.error,
        **metrics,
        "config": json.dumps(run.resolved),
        "started_at": record.started_at,
        "finished_at": now(),
        "wall_s": record.wall_s,
        "host": record.host,
        "code_version": version,
    }


def code_version() -> str:
    """``git describe`` of the source tree when it is a git checkout, else the package version."""
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        from importlib.metadata import version

        return version("risk-aware-testbed")
