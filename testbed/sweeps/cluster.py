"""A Ray cluster of several nodes on this machine, bound to the loopback interface.

For trying a cluster sweep on one machine, and for the bench and the fault tests: each
node is a ``ray start --block`` process in its own session, started as a user would on
separate machines (``--head`` first, then ``--address HEAD``), with
``--node-ip-address 127.0.0.1`` and token authentication on (``RAY_AUTH_MODE=token``, a
fresh token in ``RAY_AUTH_TOKEN``, so nothing is read from or written to ``~/.ray``). A
client joins with :attr:`LoopbackCluster.env` in its environment, set before it first
imports Ray (Ray reads ``RAY_AUTH_MODE`` then): a process of its own, or one that sets
them at its start. Closing the cluster ends
its own processes (their process groups) and no other Ray on the machine, as ``ray stop``
would.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from types import TracebackType

# How long a node gets to come up, and to go when asked (s).
START_TIMEOUT_S = 120.0
STOP_TIMEOUT_S = 3.0


class LoopbackCluster:
    """``nodes`` Ray nodes of ``cpus_per_node`` CPUs each; a context manager.

    Args:
        nodes: Nodes, the head included.
        cpus_per_node: CPUs each node offers.
        log_dir: Folder for each node's ``ray start`` output (``node-I.log``).
        worker_env: Extra environment of the worker nodes (not the head): what their
            worker processes see.

    Raises:
        RuntimeError: A node did not come up within :data:`START_TIMEOUT_S`.
    """

    def __init__(
        self,
        nodes: int,
        cpus_per_node: int,
        log_dir: str | Path,
        worker_env: dict[str, str] | None = None,
    ) -> None:
        self.port = _free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.env = {"RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(32)}
        self._nodes, self._cpus = nodes, cpus_per_node
        self._log_dir = Path(log_dir)
        self._worker_env = worker_env or {}
        self._procs: list[subprocess.Popen[bytes]] = []

    def __enter__(self) -> LoopbackCluster:
        self._log_dir.mkdir(parents=True, exist_ok=True)
        try:
            self._start(0, ["--head", "--port", str(self.port), "--include-dashboard", "false"])
            _wait_for_port(self.port)
            for index in range(1, self._nodes):
                self._start(index, ["--address", self.address])
            self._wait_for_nodes()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()

    def alive(self, index: int) -> bool:
        """Whether node ``index``'s ``ray start`` process still runs."""
        return self._procs[index].poll() is None

    def kill_node(self, index: int) -> None:
        """SIGKILL node ``index`` (0 is the head) and its processes: the node leaves."""
        _kill_group(self._procs[index], signal.SIGKILL)

    def close(self) -> None:
        """End every node, workers first, each by its process group."""
        for proc in reversed(self._procs):
            _kill_group(proc, signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(STOP_TIMEOUT_S)
            _kill_group(proc, signal.SIGKILL)  # what SIGTERM left (ray start's helpers)
            proc.wait()
        self._procs.clear()

    def _start(self, index: int, role: list[str]) -> None:
        extra = self._worker_env if index else {}
        command = [
            str(Path(sys.executable).with_name("ray")),
            "start",
            *role,
            "--node-ip-address",
            "127.0.0.1",
            "--num-cpus",
            str(self._cpus),
            "--dashboard-agent-listen-port",
            str(_free_port()),
            "--disable-usage-stats",
            "--block",
        ]
        log = (self._log_dir / f"node-{index}.log").open("wb")
        self._procs.append(
            subprocess.Popen(
                command,
                env={**os.environ, **self.env, **extra},
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        )
        log.close()

    def _wait_for_nodes(self) -> None:
        """Until every node is alive in ``ray status`` (a client of its own, then gone)."""
        script = (
            "import ray, sys, time\n"
            f"ray.init(address={self.address!r}, log_to_driver=False)\n"
            f"end = time.monotonic() + {START_TIMEOUT_S}\n"
            f"while sum(n['Alive'] for n in ray.nodes()) < {self._nodes}:\n"
            "    if time.monotonic() > end: sys.exit('nodes missing')\n"
            "    time.sleep(0.5)\n"
        )
        done = subprocess.run(
            [sys.executable, "-c", script],
            env={**os.environ, **self.env},
            capture_output=True,
            timeout=2 * START_TIMEOUT_S,
            check=False,
        )
        if done.returncode != 0:
            raise RuntimeError(f"the cluster's nodes did not all come up (logs in {self._log_dir})")


def _kill_group(proc: subprocess.Popen[bytes], sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError):  # already gone
        os.killpg(proc.pid, sig)


def _free_port() -> int:
    """A loopback TCP port that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for_port(port: int) -> None:
    end = time.monotonic() + START_TIMEOUT_S
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
            return
        except OSError:
            if time.monotonic() > end:
                raise RuntimeError(f"no Ray head came up at 127.0.0.1:{port}") from None
            time.sleep(0.2)
