"""Sweeps: spec expansion and errors, run keys, the database, and one set of numbers
whatever the backend or worker count."""

from __future__ import annotations

import dataclasses
import json
import math
import socket
import sqlite3

import pandas as pd
import pytest
from helpers import sweep_metrics, tiny_sweep

from testbed.studies.compare import CompareConfig, run_comparison
from testbed.sweeps.dispatch import MAX_ATTEMPTS
from testbed.sweeps.run import run_sweep
from testbed.sweeps.runs import runs_of
from testbed.sweeps.spec import sweep_from_mapping
from worlds.errors import InputError


@pytest.fixture(scope="module")
def serial_db(room_file, cache_dir, tmp_path_factory):
    """The tiny sweep run serially in this process."""
    path = tmp_path_factory.mktemp("serial") / "runs.db"
    outcome = run_sweep(sweep_from_mapping(tiny_sweep(room_file)), path, 1, cache_dir=cache_dir)
    assert (outcome.total, outcome.done, outcome.failed) == (4, 4, 0)
    return path


def test_grid_is_a_cartesian_product_crossed_with_zip(room_file):
    doc = tiny_sweep(room_file)
    doc["grid"] = {"planner.weight": [0, 1, 2], "lidar.max_range_m": [4, 6]}
    doc["zip"] = {"seeds": [1, 2], "mcl.min_particles": [100, 200]}
    sweep = sweep_from_mapping(doc)
    assert len(sweep.points) == 3 * 2 * 2
    assert sweep.fields == ("planner.weight", "lidar.max_range_m", "seeds", "mcl.min_particles")
    last = sweep.points[-1]
    assert last.values == {
        "planner.weight": 2,
        "lidar.max_range_m": 6,
        "seeds": 2,
        "mcl.min_particles": 200,
    }
    assert last.config.planner.weight == 2.0 and last.config.lidar.max_range_m == 6.0
    assert last.config.mcl.max_particles == 300  # the base's other fields stay


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"grid": {"lidar.max_rang": [4]}}, "grid.lidar.max_rang"),
        ({"grid": {"planner.weight": []}}, "grid.planner.weight"),
        ({"grid": {}}, "grid"),
        ({"grid": {"planner.weight": ["heavy"]}}, "grid.planner.weight"),
        ({"grid": {"planner.weight": 4}}, "grid.planner.weight"),
        ({"grid": {"seeds": [1.5]}}, "grid.seeds"),
        ({"grid": {"world": ["atlantis"]}}, "grid.world"),
        ({"base": {"world": "atlantis"}}, "base.world"),
        ({"base": {"pairs": [7]}}, "base.pairs"),
        ({"zip": {"seeds": [1, 2], "planner.seed": [0]}}, "zip"),
        ({"zip": {"seeds": [1, 2]}, "grid": {"seeds": [1]}}, "zip.seeds"),
        ({"colour": "red"}, "colour"),
        ({"name": "no spaces"}, "name"),
    ],
)
def test_bad_specs_name_the_field(room_file, change, field):
    doc = {**tiny_sweep(room_file), **change}
    if "base" in change:
        doc["base"] = {**tiny_sweep(room_file)["base"], **change["base"]}
    with pytest.raises(InputError) as err:
        sweep_from_mapping(doc, source="s.yaml")
    assert err.value.field == field and err.value.source == "s.yaml"
    assert "\n" not in str(err.value)


def test_runs_are_keyed_by_what_they_drive(room_file):
    config = CompareConfig(world=str(room_file), seeds=2)
    runs = list(runs_of(config))
    assert [(r.planner, r.seed) for r in runs] == [
        ("shortest", 0),
        ("shortest", 1),
        ("risk_aware", 0),
        ("risk_aware", 1),
    ]
    assert len({r.key for r in runs}) == 4
    heavier = {(r.planner, r.seed): r.key for r in runs_of(_weight(config, 8.0))}
    none = {(r.planner, r.seed): r.key for r in runs_of(_weight(config, 0.0))}
    for r in runs:
        # A shortest path does not depend on the weight; a risk weight of 0 plans one.
        assert (heavier[r.planner, r.seed] == r.key) == (r.planner == "shortest")
        assert none[r.planner, r.seed] == none["shortest", r.seed]
    # Seeds beyond a comparison's count do not change the runs it shares.
    more = {r.key for r in runs_of(dataclasses.replace(config, seeds=3))}
    assert {r.key for r in runs} < more


def test_a_rerun_skips_what_is_done_and_the_database_reads_with_pandas(
    serial_db, room_file, cache_dir
):
    before = sweep_metrics(serial_db)
    again = run_sweep(sweep_from_mapping(tiny_sweep(room_file)), serial_db, 1, cache_dir=cache_dir)
    assert (again.skipped, again.done, again.failed) == (4, 0, 0)
    pd.testing.assert_frame_equal(sweep_metrics(serial_db), before)
    with sqlite3.connect(serial_db) as con:
        view = pd.read_sql("SELECT * FROM sweep_results WHERE sweep = 'tiny'", con)
        (mode,) = con.execute("PRAGMA journal_mode").fetchone()
    assert mode == "wal"
    # Two points of two planners and two seeds; the shortest runs serve both weights.
    assert len(view) == 8 and view.key.nunique() == 4
    assert set(view.status) == {"done"} and view.code_version.str.len().min() > 0
    assert (view.ape_rmse_m < 0.3).all() and view.success.all()
    weights = view.point_values.map(lambda v: json.loads(v)["planner.weight"])
    risk = view[(view.planner == "risk_aware") & (weights == 4)]
    assert (risk.weight == 4.0).all() and (view[view.planner == "shortest"].weight == 0.0).all()


@pytest.mark.slow
def test_two_workers_give_the_same_numbers(serial_db, room_file, cache_dir, tmp_path):
    path = tmp_path / "pool.db"
    outcome = run_sweep(sweep_from_mapping(tiny_sweep(room_file)), path, 2, cache_dir=cache_dir)
    assert outcome.done == 4
    pd.testing.assert_frame_equal(sweep_metrics(path), sweep_metrics(serial_db))


@pytest.mark.slow
def test_ray_gives_the_same_numbers(serial_db, room_file, cache_dir, tmp_path):
    pytest.importorskip("ray")
    path = tmp_path / "ray.db"
    sweep = sweep_from_mapping(tiny_sweep(room_file))
    outcome = run_sweep(sweep, path, 2, backend="ray", cache_dir=cache_dir)
    assert outcome.done == 4
    pd.testing.assert_frame_equal(sweep_metrics(path), sweep_metrics(serial_db))


def test_a_cluster_address_where_nothing_listens_is_one_error_at_once(room_file, tmp_path):
    pytest.importorskip("ray")
    with socket.socket() as s:  # a loopback port that was free a moment ago
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sweep = sweep_from_mapping(tiny_sweep(room_file))
    with pytest.raises(InputError) as err:
        run_sweep(sweep, tmp_path / "r.db", 2, backend="ray", address=f"127.0.0.1:{port}")
    # Found by connecting first, not after ray.init's minutes of retrying.
    assert f"nothing answers at 127.0.0.1:{port}" in str(err.value)
    assert err.value.field == "address"
    assert "RAY_AUTH_MODE" in err.value.hint and "\n" not in str(err.value)


KILLER = """
import os
import signal
from pathlib import Path

from helpers import DeadReckoning


class KillsItsWorker(DeadReckoning):
    \"\"\"Dead reckoning whose construction SIGKILLs its own process while ``marker`` is
    missing (``once``: and then writes it, so the run's next attempt lives).\"\"\"

    def __init__(self, grid, lidar, *, rng, marker, once=True):
        super().__init__(grid, lidar, rng=rng)
        if not Path(marker).exists():
            if once:
                Path(marker).write_text("killed")
            os.kill(os.getpid(), signal.SIGKILL)
"""


def _killer_sweep(room_file, tmp_path, once, seeds=2):
    (tmp_path / "killer.py").write_text(KILLER)
    spec = tiny_sweep(room_file, seeds=seeds)
    spec["base"]["localiser"] = {
        "name": f"{tmp_path / 'killer.py'}:KillsItsWorker",
        "options": {"marker": str(tmp_path / "marker"), "once": once},
    }
    return sweep_from_mapping(spec)


@pytest.mark.slow
def test_a_killed_pool_worker_has_its_runs_retried_to_a_clean_sweeps_rows(
    room_file, cache_dir, tmp_path
):
    sweep = _killer_sweep(room_file, tmp_path, once=True)
    (tmp_path / "marker").write_text("")  # no kill: the clean sweep
    clean = run_sweep(sweep, tmp_path / "clean.db", 1, cache_dir=cache_dir)
    (tmp_path / "marker").unlink()  # the first localiser built kills its worker
    killed = run_sweep(sweep, tmp_path / "killed.db", 2, cache_dir=cache_dir)
    assert (tmp_path / "marker").read_text() == "killed"
    assert killed.done == clean.done == 4 and killed.failed == 0
    pd.testing.assert_frame_equal(
        sweep_metrics(tmp_path / "killed.db"), sweep_metrics(tmp_path / "clean.db")
    )
    with sqlite3.connect(tmp_path / "killed.db") as con:
        assert con.execute("SELECT COUNT(*), COUNT(DISTINCT key) FROM runs").fetchone() == (4, 4)


@pytest.mark.slow
def test_runs_whose_worker_dies_every_time_are_failed_with_the_reason(
    room_file, cache_dir, tmp_path
):
    sweep = _killer_sweep(room_file, tmp_path, once=False, seeds=1)
    outcome = run_sweep(sweep, tmp_path / "r.db", 2, cache_dir=cache_dir)
    assert outcome.done == 0 and outcome.failed == 2
    with sqlite3.connect(tmp_path / "r.db") as con:
        errors = {e for (e,) in con.execute("SELECT error FROM runs WHERE status = 'failed'")}
    assert errors == {
        f"WorkerDied: its worker died {MAX_ATTEMPTS} times (killed, out of memory, node lost)"
    }


def test_the_comparison_is_a_one_point_sweep(serial_db, room_file, cache_dir):
    """``testbed compare``'s runs are the sweep's runs: same keys' numbers."""
    point = sweep_from_mapping(tiny_sweep(room_file)).points[1]
    comparison = run_comparison(point.config, cache_dir=cache_dir)
    by_run = {(r.planner, r.seed): r.key for r in runs_of(point.config)}
    stored = sweep_metrics(serial_db)
    for row in comparison.rows():
        db_row = stored.loc[by_run[row.planner, row.seed]]
        for name in ("ape_rmse_m", "ape_max_m", "path_length_m", "cost_integral"):
            assert math.isclose(db_row[name], getattr(row, name), rel_tol=0, abs_tol=0)


def test_failed_runs_are_recorded_and_retried(room_file, cache_dir, tmp_path):
    doc = tiny_sweep(room_file, seeds=1)
    # The start, 0.8 m from a wall, is in collision at a 0.85 m planning radius: no path.
    doc["base"]["robot"] = {"planning_margin_m": 0.6}
    sweep = sweep_from_mapping(doc)
    path = tmp_path / "failed.db"
    first = run_sweep(sweep, path, 1, cache_dir=cache_dir)
    assert first.failed == first.total == 2
    with sqlite3.connect(path) as con:
        errors = [e for (e,) in con.execute("SELECT error FROM runs WHERE status = 'failed'")]
    assert len(errors) == 2 and all("in collision" in e for e in errors)
    assert run_sweep(sweep, path, 1, cache_dir=cache_dir).skipped == 2
    retried = run_sweep(sweep, path, 1, retry_failed=True, cache_dir=cache_dir)
    assert (retried.skipped, retried.failed) == (0, 2)
    with sqlite3.connect(path) as con:
        assert con.execute("SELECT COUNT(*) FROM runs").fetchone() == (2,)


def _weight(config: CompareConfig, weight: float) -> CompareConfig:
    return dataclasses.replace(config, planner=dataclasses.replace(config.planner, weight=weight))
