"""Where a sweep's runs are done: in this process, on a pool of worker processes, or on Ray.

:func:`open_workers` starts the workers once; :meth:`Workers.run` may then be called many
times (a search asks for a few runs per trial) and every call finds the same warm workers:
a worker process keeps its :mod:`~testbed.experiments.cache` (world, grid and its distance
field, cost maps, planned paths) from batch to batch and from call to call.

Batches (:class:`_Queue`): the runs that drive one planned path stay together, so each
path is planned by one worker, and the batches shrink as the sweep nears its end (guided
self-scheduling: a batch holds about ``1 / (2 * workers)`` of the runs still waiting, and
no less than one run), so no worker waits idle while another works through a long batch.
Only as many batches as there are workers are in flight; the next is cut when one returns.

Faults: a pool worker that dies (SIGKILL, out of memory) breaks the pool; every batch in
flight goes to a fresh pool, each at most :data:`MAX_ATTEMPTS` times, then its runs are
recorded ``failed`` (``WorkerDied``). On Ray a batch is a task that Ray itself runs again,
up to the same bound, when its worker process or its node dies (a node that leaves the
cluster has its batches rescheduled on the nodes that remain). Ray tasks rather than
actors: Ray keeps its worker processes from task to task, so their caches carry over just
as an actor's would, and a task lost with its node is placed again wherever a CPU is free,
where a restarted actor would wait for a free CPU on a cluster that has one less. A run's
numbers depend on its config and seed alone, so a rerun gives the same row.
"""

from __future__ import annotations

import contextlib
import math
import socket
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from testbed.sweeps.runs import Run, RunRecord, execute, execute_batch, lost
from worlds.errors import InputError

# A batch whose worker dies goes to a worker again, at most this many times in all; then
# its runs are recorded as failed, with the reason.
MAX_ATTEMPTS = 3
# A batch holds about 1 / (BATCH_SHARE * workers) of the runs still waiting.
BATCH_SHARE = 2
# prctl(2) option: the signal a process gets when its parent dies.
PR_SET_PDEATHSIG = 1

# What a client of a token-authenticated cluster needs (Ray 2.59 and later).
CLUSTER_HINT = (
    "start the head there with `ray start --head --port PORT`; for a cluster with token "
    "authentication export its RAY_AUTH_MODE=token and its token (RAY_AUTH_TOKEN, "
    "RAY_AUTH_TOKEN_PATH or ~/.ray/auth_token; `ray get-auth-token` prints it)"
)

# Called with each finished run's record, in the coordinating process.
Finished = Callable[[RunRecord], None]
Batch = tuple[list[Run], int]  # the runs and the attempt it is


class _Queue:
    """The runs waiting, grouped by the path they drive, cut into shrinking batches."""

    def __init__(self, todo: list[Run], n_workers: int) -> None:
        groups: dict[str, list[Run]] = {}
        for run in todo:
            groups.setdefault(run.path_key, []).append(run)
        self._groups = deque(groups.values())
        self._again: deque[Batch] = deque()
        self._n_workers = n_workers

    def __bool__(self) -> bool:
        return bool(self._groups or self._again)

    def take(self) -> Batch:
        """The next batch: one to try again first, else whole path groups while they fit
        the batch size, else the first part of the next group."""
        if self._again:
            return self._again.popleft()
        waiting = sum(len(g) for g in self._groups)
        size = max(1, math.ceil(waiting / (BATCH_SHARE * self._n_workers)))
        batch: list[Run] = []
        while self._groups and len(batch) + len(self._groups[0]) <= size:
            batch += self._groups.popleft()
        if not batch:
            group = self._groups[0]
            batch, self._groups[0] = group[:size], group[size:]
        return batch, 1

    def again(self, batch: Batch, finished: Finished) -> None:
        """A batch whose worker died: queued for another attempt, or its runs failed."""
        runs, attempt = batch
        if attempt < MAX_ATTEMPTS:
            self._again.append((runs, attempt + 1))
            return
        for run in runs:
            finished(lost(run, attempt))


class Workers:
    """Started workers (see the module docstring): :meth:`run` does runs on them. This
    base is one worker, this process, doing the runs in order."""

    def __init__(self, n_workers: int, cache_dir: str | Path | None) -> None:
        self.n_workers = n_workers
        self.cache_dir = cache_dir

    def run(self, todo: list[Run], finished: Finished) -> None:
        """Do every run, calling ``finished`` here with each record as it arrives."""
        for run in todo:
            finished(execute(run, self.cache_dir))

    def close(self) -> None:
        """Stop the workers (this process goes on)."""


class _PoolWorkers(Workers):
    """A pool of spawned worker processes, kept from call to call until one dies."""

    def __init__(self, n_workers: int, cache_dir: str | Path | None) -> None:
        super().__init__(n_workers, cache_dir)
        self._pool: ProcessPoolExecutor | None = None

    def run(self, todo: list[Run], finished: Finished) -> None:
        from concurrent.futures import CancelledError
        from concurrent.futures.process import BrokenProcessPool

        queue = _Queue(todo, self.n_workers)
        pending: dict[Future[list[RunRecord]], Batch] = {}
        try:
            while queue or pending:
                while queue and len(pending) < self.n_workers:
                    batch = queue.take()
                    pending[self._started().submit(execute_batch, batch[0], self.cache_dir)] = batch
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    batch = pending.pop(future)
                    try:
                        records = future.result()
                    except (BrokenProcessPool, CancelledError):  # a worker died: pool gone
                        self._broken()
                        queue.again(batch, finished)
                        continue
                    for record in records:
                        finished(record)
        except BaseException:  # Ctrl-C: drop the queued runs, do not wait for those in flight
            self._broken()
            raise

    def _started(self) -> ProcessPoolExecutor:
        import multiprocessing

        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.n_workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_die_with_parent,
            )
        return self._pool

    def _broken(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None


class _RayWorkers(Workers):
    """Ray tasks on a local instance of ``n_workers`` CPUs or on a cluster's CPUs."""

    def __init__(
        self, ray: Any, n_workers: int, cache_dir: str | Path | None, started: bool
    ) -> None:
        super().__init__(n_workers, cache_dir)
        self._ray = ray
        self._started = started  # this process joined or started Ray: it leaves it too
        self._task = ray.remote(num_cpus=1, max_retries=MAX_ATTEMPTS - 1)(execute_batch)

    def run(self, todo: list[Run], finished: Finished) -> None:
        from ray.exceptions import RayError, RayTaskError

        queue = _Queue(todo, self.n_workers)
        folder = None if self.cache_dir is None else str(self.cache_dir)
        pending: dict[Any, Batch] = {}
        while queue or pending:
            while queue and len(pending) < self.n_workers:
                batch = queue.take()
                pending[self._task.remote(batch[0], folder)] = batch
            (ref,), _ = self._ray.wait(list(pending), num_returns=1)
            runs, _ = pending.pop(ref)
            try:
                records = self._ray.get(ref)
            except RayTaskError:
                raise
            except RayError:  # Ray's retries spent: worker or node lost
                records = [lost(run, MAX_ATTEMPTS) for run in runs]
            for record in records:
                finished(record)

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()


@contextlib.contextmanager
def open_workers(
    backend: str,
    n_workers: int,
    address: str | None = None,
    cache_dir: str | Path | None = None,
) -> Iterator[Workers]:
    """Start the workers of a backend, and stop them at the end of the block.

    Args:
        backend: ``local`` (this process with one worker, else a process pool) or ``ray``.
        n_workers: Processes (local) or CPUs of a local Ray instance; on a cluster
            (``address``) the cluster's CPUs are used and this sets the batches in flight.
        address: A Ray cluster to join (``None``: start a local instance).
        cache_dir: Alignability-map cache folder (``None``: the user cache).

    Raises:
        InputError: Ray not installed, or the cluster cannot be joined.
    """
    if backend == "ray":
        workers: Workers = _ray_workers(n_workers, address, cache_dir)
    elif n_workers == 1:
        workers = Workers(1, cache_dir)
    else:
        workers = _PoolWorkers(n_workers, cache_dir)
    try:
        yield workers
    finally:
        workers.close()


def _ray_workers(n_workers: int, address: str | None, cache_dir: str | Path | None) -> Workers:
    try:
        import ray
    except ImportError:
        raise InputError(
            "the ray backend needs Ray",
            field="backend",
            hint="pip install -e '.[ray]', or use --backend local",
        ) from None
    started = not ray.is_initialized()  # else: the caller's own Ray session, used as it is
    if started and address is None:  # "local": a new instance, never a cluster found here
        ray.init(address="local", num_cpus=n_workers, include_dashboard=False, log_to_driver=False)
    elif started:
        _join_cluster(ray, address)
    if address is not None:
        n_workers = max(1, int(ray.cluster_resources().get("CPU", n_workers)))
    return _RayWorkers(ray, n_workers, cache_dir, started)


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


def _die_with_parent() -> None:
    """Linux: a pool worker gets SIGKILL when the coordinator dies (killed or not), so no
    orphan goes on with a run whose result nobody will write."""
    import ctypes
    import signal

    # Not Linux: no prctl; a worker then ends when it finds its queue closed.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
