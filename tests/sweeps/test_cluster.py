"""A sweep on a two-node Ray cluster on the loopback interface whose worker node dies mid-sweep:
its runs are rescheduled on the head, to a clean sweep's rows, none twice."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys

import pandas as pd
import pytest
import yaml
from helpers import sweep_metrics, tiny_sweep

from testbed.sweeps.cluster import LoopbackCluster
from testbed.sweeps.run import run_sweep
from testbed.sweeps.spec import sweep_from_mapping

NODE_KILLER = """
import os
import signal
from pathlib import Path

from helpers import DeadReckoning


class KillsItsNode(DeadReckoning):
    \"\"\"Dead reckoning whose construction, on a node whose processes see KILL_NODE_MARKER
    and before that file exists, writes it and SIGKILLs the node: the process group of its
    raylet (this worker's parent: the node's ``ray start`` and raylet), then itself.\"\"\"

    def __init__(self, grid, lidar, *, rng):
        super().__init__(grid, lidar, rng=rng)
        marker = os.environ.get("KILL_NODE_MARKER")
        if marker and not Path(marker).exists():
            Path(marker).write_text(str(os.getpid()))
            os.killpg(os.getpgid(os.getppid()), signal.SIGKILL)
            os.kill(os.getpid(), signal.SIGKILL)
"""


@pytest.mark.slow
def test_a_node_that_leaves_has_its_runs_rescheduled(room_file, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    (tmp_path / "killer.py").write_text(NODE_KILLER)
    spec = tiny_sweep(room_file)
    spec["base"]["localiser"] = {"name": f"{tmp_path / 'killer.py'}:KillsItsNode"}
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump(spec))
    clean = run_sweep(sweep_from_mapping(spec), tmp_path / "clean.db", 1)  # fills the cache
    marker = tmp_path / "node-killed"
    # The nodes' workers import this checkout and the tests' helpers, as the tests do.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in sys.path if p))
    with LoopbackCluster(2, 1, tmp_path / "logs", {"KILL_NODE_MARKER": str(marker)}) as cluster:
        # A client of its own: Ray reads RAY_AUTH_MODE when it is first imported.
        sweep = [sys.executable, "-m", "testbed.cli.main", "sweep", str(tmp_path / "sweep.yaml")]
        done = subprocess.run(
            [
                *sweep,
                "--backend",
                "ray",
                "--address",
                cluster.address,
                "--db",
                str(tmp_path / "ray.db"),
            ],
            env=os.environ | cluster.env,
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        assert done.returncode == 0, done.stderr[-2000:]
        assert marker.exists(), "the worker node never ran a run"
        assert not cluster.alive(1) and cluster.alive(0)
    # Four batches of one run, one per node at a time: the worker node's first run killed it.
    assert clean.done == 4 and "4 done, 0 failed" in done.stdout
    pd.testing.assert_frame_equal(
        sweep_metrics(tmp_path / "ray.db"), sweep_metrics(tmp_path / "clean.db")
    )
    with sqlite3.connect(tmp_path / "ray.db") as con:
        assert con.execute("SELECT COUNT(*), COUNT(DISTINCT key) FROM runs").fetchone() == (4, 4)
