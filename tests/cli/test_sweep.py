"""testbed sweep and testbed report: bad specs, a sweep killed and resumed, the report."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time

import pandas as pd
import pytest
import yaml
from helpers import box_world, sweep_metrics, tiny_sweep
from typer.testing import CliRunner

from testbed.cli.main import app
from testbed.sweeps.run import run_sweep
from testbed.sweeps.spec import sweep_from_mapping


@pytest.fixture(scope="module")
def room_file(tmp_path_factory):
    return box_world().save(tmp_path_factory.mktemp("room") / "room.yaml")


def write_spec(folder, doc) -> str:
    path = folder / "sweep.yaml"
    path.write_text(yaml.safe_dump(doc))
    return str(path)


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        ({"planner.wieght": [1]}, "field 'grid.planner.wieght': unknown key"),
        ({"planner.weight": []}, "field 'grid.planner.weight': no values"),
        ({"planner.weight": ["x"]}, "field 'grid.planner.weight'"),
        ({"world": ["atlantis"]}, "field 'grid.world': unknown world 'atlantis'"),
    ],
)
def test_bad_spec_is_one_line_exit_2_and_writes_nothing(room_file, tmp_path, grid, message):
    spec = write_spec(tmp_path, {**tiny_sweep(room_file), "grid": grid})
    db = tmp_path / "out" / "runs.db"
    result = CliRunner().invoke(app, ["sweep", spec, "--db", str(db)])
    assert result.exit_code == 2
    line = result.output.strip()
    assert "\n" not in line and message in line and spec in line
    assert not db.exists() and not db.parent.exists()


def test_unknown_backend_writes_nothing(room_file, tmp_path):
    spec = write_spec(tmp_path, tiny_sweep(room_file))
    db = tmp_path / "runs.db"
    result = CliRunner().invoke(app, ["sweep", spec, "--db", str(db), "--backend", "spark"])
    assert result.exit_code == 2 and "unknown backend" in result.output
    assert not db.exists()


@pytest.mark.slow
def test_a_killed_sweep_resumes_to_the_uninterrupted_numbers(room_file, tmp_path, monkeypatch):
    """SIGKILL the coordinator mid-sweep, run again: one row per run, the numbers of a run
    never killed. Resuming is the coordinator's (the database), whatever the backend: the
    same test on a local Ray instance took 50 s of the suite's five minutes, and Ray's own
    faults are tested in tests/sweeps/test_cluster.py."""
    backend = ["--workers", "1"]
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    doc = tiny_sweep(room_file, seeds=3)
    spec = write_spec(tmp_path, doc)
    killed_db = tmp_path / "killed.db"
    reference_db = tmp_path / "reference.db"
    run_sweep(sweep_from_mapping(doc), reference_db, 1)  # also fills the cost-map cache
    total = 6
    cmd = [sys.executable, "-m", "testbed.cli.main", "sweep", spec, "--db", str(killed_db)]
    proc = subprocess.Popen([*cmd, *backend], env=os.environ | {"PYTHONPATH": _path()})
    try:
        rows = _wait_for_rows(killed_db, proc)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    at_kill = _count(killed_db)
    assert 1 <= rows <= at_kill < total, "the kill must land mid-sweep"
    resumed = CliRunner().invoke(app, ["sweep", spec, "--db", str(killed_db), *backend])
    assert resumed.exit_code == 0, resumed.output
    assert f"{at_kill} already in" in resumed.output
    with sqlite3.connect(killed_db) as con:
        keys = [k for (k,) in con.execute("SELECT key FROM runs")]
    assert len(keys) == len(set(keys)) == total
    pd.testing.assert_frame_equal(sweep_metrics(killed_db), sweep_metrics(reference_db))

    report = CliRunner().invoke(app, ["report", str(killed_db), "--out", str(tmp_path / "rep")])
    assert report.exit_code == 0, report.output
    assert "knee of the front" in report.output and "planner.weight" in report.output
    groups = pd.read_csv(tmp_path / "rep" / "groups.csv")
    assert len(groups) == 4 and set(groups.planner) == {"shortest", "risk_aware"}
    assert (tmp_path / "rep" / "pareto.png").stat().st_size > 10_000


def test_report_of_a_missing_database(tmp_path):
    result = CliRunner().invoke(app, ["report", str(tmp_path / "none.db")])
    assert result.exit_code == 2 and "no results database" in result.output
    assert not (tmp_path / "none.db").exists()


def _wait_for_rows(path, proc, timeout_s: float = 300.0) -> int:
    """Poll until the sweep has committed a run; returns how many it had."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the sweep ended before it was killed"
        if path.exists():
            n = _count(path)
            if n:
                return n
        time.sleep(0.02)
    raise AssertionError("no run finished in time")


def _count(path) -> int:
    try:
        with sqlite3.connect(path, timeout=5) as con:
            return con.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    except sqlite3.OperationalError:  # the schema is not there yet
        return 0


def _path() -> str:
    return os.pathsep.join(p for p in sys.path if p)
