"""planners.benchmark and ``testbed plan-bench``: OMPL logs and the Planner Arena database."""

import math
import sqlite3

import numpy as np
import pytest
from helpers import box_world

from planners import grid_plan
from planners.benchmark import (
    BenchmarkConfig,
    make_query,
    run_benchmark,
    summarise,
    write_database,
)
from worlds import OccupancyGrid
from worlds.errors import InputError

RES = 0.05
PLANNERS = ("rrt_star", "bit_star")
RUNS = 2


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    world = box_world()
    grid = OccupancyGrid.from_world(world, RES)
    risk = np.zeros(grid.shape)
    risk[:, grid.shape[1] // 3 : 2 * grid.shape[1] // 3] = 1.0
    start, goal = world.poses(["start", "goal"])
    queries = [make_query("box-across", start, goal), make_query("box-back", goal, start)]
    config = BenchmarkConfig(planners=PLANNERS, runs=RUNS, time_limit_s=1.0, weight=2.0)
    calls = []
    out = tmp_path_factory.mktemp("bench")
    rep = run_benchmark(grid, queries, risk, config, out, progress=lambda d, t: calls.append(d))
    optimum = grid_plan(grid, start, goal, risk, weight=2.0).objective
    return rep, calls, optimum


def test_logs_are_ompl_benchmark_logs(report):
    rep, _, _ = report
    assert [p.name for p in rep.log_paths] == ["box-across.log", "box-back.log"]
    text = rep.log_paths[0].read_text()
    assert text.startswith("OMPL version")
    for line in (
        "Experiment box-across",
        "3 experiment properties",
        "grid_optimum REAL = ",
        "geometric_rrt_star",
        "geometric_bit_star",
    ):
        assert line in text


def test_database_has_planner_arena_tables(report):
    rep, _, optimum = report
    with sqlite3.connect(rep.database) as con:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
        assert {"experiments", "plannerConfigs", "enums", "runs", "progress"} <= tables
        assert {"bestPlannerConfigsPerExperiment", "bestPlannerConfigs"} <= tables
        experiments = con.execute("SELECT name, runcount, weight, grid_optimum FROM experiments")
        rows = experiments.fetchall()
        assert [r[0] for r in rows] == ["box-across", "box-back"]
        assert all(r[1] == RUNS and r[2] == 2.0 for r in rows)
        assert rows[0][3] == pytest.approx(optimum)
        runs = con.execute("SELECT COUNT(*), SUM(solved) FROM runs").fetchone()
        assert runs == (2 * len(PLANNERS) * RUNS, 2 * len(PLANNERS) * RUNS)
        assert con.execute("SELECT COUNT(*) FROM progress").fetchone()[0] > 0


def test_summaries_compare_against_the_grid_optimum(report):
    rep, calls, _ = report
    assert calls == list(range(1, 2 * len(PLANNERS) * RUNS + 1))
    assert {(s.experiment, s.planner) for s in rep.summaries} == {
        (e, p) for e in ("box-across", "box-back") for p in PLANNERS
    }
    for s in rep.summaries:
        assert s.solved == s.runs == RUNS
        # OMPL's costs are exact integrals: no better than the continuous optimum, which
        # the 16-connected lattice overstates by at most ~3 %.
        assert s.ratio_mean >= 1.0 / 1.03
        assert s.reached <= s.runs
        assert (s.reached > s.runs / 2) == math.isfinite(s.time_to_reach_s)
    assert summarise(rep.database) == rep.summaries
    loose = summarise(rep.database, tolerance=10.0)
    assert all(s.reached == s.runs for s in loose)


def test_bad_config_and_inputs(tmp_path):
    for kwargs, field in [
        ({"planners": ("nope",)}, "benchmark.planners"),
        ({"planners": ()}, "benchmark.planners"),
        ({"runs": 0}, "benchmark.runs"),
        ({"time_limit_s": -1.0}, "benchmark.time_limit_s"),
        ({"seed": -2}, "benchmark.seed"),
        ({"runs": 2.0}, "benchmark.runs"),
    ]:
        with pytest.raises(InputError) as err:
            BenchmarkConfig(**kwargs)
        assert err.value.field == field
    with pytest.raises(InputError):
        make_query("has space", (1.0, 1.0), (2.0, 2.0))
    with pytest.raises(InputError, match="not found"):
        write_database([tmp_path / "missing.log"], tmp_path / "x.db")
    grid = OccupancyGrid.from_world(box_world(), RES)
    with pytest.raises(InputError, match="in collision"):
        run_benchmark(
            grid, [make_query("bad", (3.0, 2.0), (9.0, 4.0))], None, BenchmarkConfig(), tmp_path
        )
