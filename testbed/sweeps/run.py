"""Sweeps: every run of every point of a sweep, on a process pool or Ray, into one database.

A run is one drive of a comparison: (point's config, pair, planner, seed). Its results
are a pure function of its resolved config and seed (:func:`execute`: world, grid, cost
map and path from the process's :mod:`~testbed.experiments.cache`, then
:func:`~testbed.studies.compare.drive`, the comparison's own run), so the serial
loop, a local process pool and Ray tasks give the same numbers, whatever the number of
workers. A run is keyed by a hash of that config and seed (:func:`run_key`); a shortest
path is planned with weight 0 whatever the point's ``planner.weight``, so its runs are
keyed (and driven) once for every weight. Pool and Ray tasks are batches of the runs
that drive the same path, so each path is planned by one worker.

:func:`run_sweep` registers the sweep's members in the database (:mod:`~testbed.sweeps.db`),
skips the runs already there (``done``, and ``failed`` unless retried), dispatches the
rest and writes each result as it arrives, in one transaction, from this (the
coordinating) process. Killing it loses the runs in flight and nothing else; running
it again finishes the sweep.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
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
from testbed.sweeps.spec import Sweep
from worlds.config import to_plain
from worlds.errors import InputError

BACKENDS = ("local", "ray")
# prctl(2) option: the signal a process gets when its parent dies.
PR_SET_PDEATHSIG = 1

# Progress callback: ``progress(done, failed, total)``, runs already in the database counted.
Progress = Callable[[int, int, int], None]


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
    started = _now()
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
    if backend not in BACKENDS:
        raise InputError(f"unknown backend {backend!r}", field="backend", hint="local or ray")
    if address is not None and backend != "ray":
        raise InputError("an address needs the ray backend", field="address")
    n_workers = _cpus() if workers is None else workers
    if n_workers < 1:
        raise InputError(f"need at least one worker, got {n_workers}", field="workers")
    runs, members = _expand(sweep)
    con = db.connect(db_path)
    try:
        db.register_sweep(con, sweep.name, to_plain(sweep.config), sweep.fields, members, _now())
        known = db.statuses(con)
        skip = {"done", "failed"} - ({"failed"} if retry_failed else set())
        todo = [r for r in runs.values() if known.get(r.key) not in skip]
        skipped = len(runs) - len(todo)
        counts = {"done": 0, "failed": 0}
        failed_before = sum(known.get(k) == "failed" for k in runs) if not retry_failed else 0
        version = code_version()
        t0 = time.perf_counter()

        def finished(record: RunRecord) -> None:
            db.write_run(con, _db_row(runs[record.key], record, version))
            counts[record.status] += 1
            if progress is not None:
                progress(
                    skipped + counts["done"] + counts["failed"],
                    failed_before + counts["failed"],
                    len(runs),
                )

        if progress is not None:
            progress(skipped, failed_before, len(runs))
        if len(todo) > 1 and n_workers > 1 and address is None:
            _prebuild_cost_maps(todo, cache_dir)
        if backend == "ray":
            _dispatch_ray(todo, n_workers, address, cache_dir, finished)
        elif n_workers == 1 or len(todo) <= 1:
            for run in todo:
                finished(execute(run, cache_dir))
        else:
            _dispatch_pool(todo, n_workers, cache_dir, finished)
        return SweepOutcome(
            len(runs), skipped, counts["done"], counts["failed"], time.perf_counter() - t0
        )
    finally:
        con.close()


def _expand(sweep: Sweep) -> tuple[dict[str, Run], list[db.Member]]:
    """The sweep's distinct runs by key (first occurrence kept), and every member."""
    runs: dict[str, Run] = {}
    members = []
    for point in sweep.points:
        for run in runs_of(point.config):
            runs.setdefault(run.key, run)
            members.append(
                db.Member(point.index, point.values, run.planner, run.pair_name, run.seed, run.key)
            )
    return runs, members


def execute_batch(runs: list[Run], cache_dir: str | Path | None = None) -> list[RunRecord]:
    """:func:`execute` for runs that share a planned path, in one process, in order."""
    return [execute(run, cache_dir) for run in runs]


def _batches(todo: list[Run], n_workers: int) -> list[list[Run]]:
    """The runs grouped by the path they drive (so each path is planned by one worker),
    groups cut to keep at least about two tasks per worker."""
    groups: dict[str, list[Run]] = {}
    for run in todo:
        plan_inputs = {k: v for k, v in run.resolved["experiment"].items() if k != "seed"}
        groups.setdefault(run_key({**run.resolved, "experiment": plan_inputs}), []).append(run)
    size = max(1, len(todo) // (2 * n_workers))
    return [g[i : i + size] for g in groups.values() for i in range(0, len(g), size)]


# A batch whose worker process dies (SIGKILL, out of memory) goes to a fresh pool again, at
# most this many times in all; then its runs are recorded as failed, with the reason.
MAX_ATTEMPTS = 3


def _dispatch_pool(
    todo: list[Run],
    n_workers: int,
    cache_dir: str | Path | None,
    finished: Callable[[RunRecord], None],
) -> None:
    """Run on a pool of fresh (spawned) processes, each keeping its own caches.

    A worker that dies breaks the whole pool (``BrokenProcessPool`` for every batch not yet
    returned): those batches go to a new pool, each at most :data:`MAX_ATTEMPTS` times. A
    run's numbers depend on its config and seed alone, so a rerun gives the same row.
    """
    import multiprocessing
    from concurrent.futures.process import BrokenProcessPool

    context = multiprocessing.get_context("spawn")
    queue = [(batch, 1) for batch in _batches(todo, n_workers)]
    while queue:
        pool = ProcessPoolExecutor(
            max_workers=n_workers, mp_context=context, initializer=_die_with_parent
        )
        broken = []
        try:
            pending = {pool.submit(execute_batch, b, cache_dir): (b, n) for b, n in queue}
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    batch, attempt = pending.pop(future)
                    try:
                        records = future.result()
                    except BrokenProcessPool:
                        broken.append((batch, attempt))
                        continue
                    for record in records:
                        finished(record)
        except BaseException:  # Ctrl-C: drop the queued runs, do not wait for those in flight
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()
        queue = [(b, n + 1) for b, n in broken if n < MAX_ATTEMPTS]
        for batch, attempt in broken:
            if attempt >= MAX_ATTEMPTS:
                for run in batch:
                    finished(_lost(run, attempt))


def _lost(run: Run, attempts: int) -> RunRecord:
    """The record of a run whose worker process died at every attempt."""
    reason = f"WorkerDied: its worker process died {attempts} times (killed, or out of memory)"
    metrics = dict.fromkeys(db.METRIC_NAMES)
    return RunRecord(run.key, "failed", metrics, reason, _now(), 0.0, socket.gethostname())


def _die_with_parent() -> None:
    """Linux: a pool worker gets SIGKILL when the coordinator dies (killed or not), so no
    orphan goes on with a run whose result nobody will write."""
    import ctypes
    import signal

    # Not Linux: no prctl; a worker then ends when it finds its queue closed.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def _prebuild_cost_maps(runs: list[Run], cache_dir: str | Path | None) -> None:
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


def _dispatch_ray(
    todo: list[Run],
    n_workers: int,
    address: str | None,
    cache_dir: str | Path | None,
    finished: Callable[[RunRecord], None],
) -> None:
    """Run as Ray tasks, on a local instance of ``n_workers`` CPUs or the cluster at
    ``address``; Ray reuses its worker processes, so their caches carry over."""
    try:
        import ray
    except ImportError:
        raise InputError(
            "the ray backend needs Ray",
            field="backend",
            hint="pip install -e '.[ray]', or use --backend local",
        ) from None
    started = not ray.is_initialized()
    if started:
        if address is None:
            ray.init(num_cpus=n_workers, include_dashboard=False, log_to_driver=False)
        else:
            _join_cluster(ray, address)
    try:
        task = ray.remote(num_cpus=1)(execute_batch)
        folder = None if cache_dir is None else str(cache_dir)
        pending = [task.remote(b, folder) for b in _batches(todo, n_workers)]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for record in ray.get(done[0]):
                finished(record)
    finally:
        if started:
            ray.shutdown()


# What a client of a token-authenticated cluster needs (Ray 2.59 and later).
CLUSTER_HINT = (
    "start the head there with `ray start --head --port PORT`; for a cluster with token "
    "authentication export its RAY_AUTH_MODE=token and its token (RAY_AUTH_TOKEN, "
    "RAY_AUTH_TOKEN_PATH or ~/.ray/auth_token; `ray get-auth-token` prints it)"
)


def _join_cluster(ray: Any, address: str) -> None:
    """``ray.init(address=...)``, failing in a line: nothing listening at the address is
    found at once (``ray.init`` would wait minutes for it), and a refused connection
    (authentication) is one :class:`InputError` with the fix."""
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if address != "auto" and port.isdigit():
        try:
            socket.create_connection((host or "127.0.0.1", int(port)), timeout=3.0).close()
        except OSError as exc:
            raise InputError(
                f"nothing answers at {address}: {exc.strerror or exc}",
                field="address",
                hint=CLUSTER_HINT,
            ) from None
    try:
        ray.init(address=address, log_to_driver=False)
    except Exception as exc:  # Ray reports refusals as ConnectionError, RuntimeError, ...
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(
            f"cannot join the Ray cluster at {address}: {first}",
            field="address",
            hint=CLUSTER_HINT,
        ) from None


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
        "finished_at": _now(),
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


def _cpus() -> int:
    return len(os.sched_getaffinity(0))


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
