"""OMPL benchmarks of the registry's planners: benchmark logs and a Planner Arena database.

:func:`run_benchmark` runs ``ompl.tools.Benchmark`` (bound in the ompl 2.0.1 wheel) once
per start/goal query on the same problem :func:`planners.plan` solves (grid validity, the
risk-aware objective) and writes OMPL's text log per query. :func:`write_database` turns
the logs into the SQLite database Planner Arena (plannerarena.org, or the
``mmoll/plannerarena`` Docker image) reads, with the wheel's own parser (the functions of
``ompl_benchmark_statistics.py``: tables ``experiments``, ``plannerConfigs``, ``enums``,
``runs``, ``progress`` and the best-planner views). Each experiment also records, as
experiment parameters, the weight, the robot radius and the exact grid optimum of its
query, so :func:`summarise` can report how close each planner gets and when.

Benchmarks stop on the clock and measure the raw planners: OMPL's path simplification is
off (it ignores the custom cost) and the cost-aware refinement of :func:`planners.plan` is
not applied, so the costs are upper bounds of what :func:`planners.plan` returns from the
same search. FMT* logs no best cost; the database gets each run's exact path cost instead.
"""

from __future__ import annotations

import contextlib
import io
import math
import sqlite3
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from numpy.typing import ArrayLike, NDArray
from ompl import base as ob
from ompl import tools as ot
from ompl import util as ou
from pydantic import Field, field_validator

from planners.grid_reference import grid_plan
from planners.objectives import CostGrid
from planners.planning import (
    DEFAULT_WEIGHT,
    MAX_SEED,
    PLANNERS,
    ROBOT_RADIUS_M,
    resolve_planner,
    simple_setup,
)
from worlds.config import Count, Integer, NonNegativeFloat, PositiveFloat, stage
from worlds.errors import InputError
from worlds.grid import OccupancyGrid

# OMPL's benchmark logs name geometric planners "geometric_<planner name>".
PLANNER_PREFIX = "geometric_"
DATABASE_NAME = "benchmark.db"
# A run "reaches" the optimum when its best cost is within this fraction above it.
DEFAULT_TOLERANCE = 0.1

# progress(runs done, runs in total)
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class Query:
    """One start/goal query: an experiment of the benchmark.

    Args:
        name: Experiment name (letters, digits, ``_`` and ``-``), e.g. ``warehouse-aisle_1``.
        start, goal: ``(2,)`` world ``(x, y)`` (m).
    """

    name: str
    start: NDArray[np.float64]
    goal: NDArray[np.float64]


@stage("benchmark")
class BenchmarkConfig:
    """What to benchmark and how long.

    Args:
        planners: Registry names.
        runs: Runs per planner and query.
        time_limit_s: Wall-clock limit per run (s).
        weight: Weight of the risk integral (``0``: shortest paths).
        robot_radius_m: Disc footprint radius the grid is inflated by (m).
        memory_limit_mb: OMPL's memory limit per run (MB).
        update_interval_s: Period of the best-cost progress samples (s).
        seed: Seeds OMPL's random number generator once, before the first query.
    """

    planners: tuple[str, ...] = tuple(PLANNERS)
    runs: Count = 5
    time_limit_s: PositiveFloat = 1.0
    weight: NonNegativeFloat = DEFAULT_WEIGHT
    robot_radius_m: NonNegativeFloat = ROBOT_RADIUS_M
    memory_limit_mb: PositiveFloat = 4096.0
    update_interval_s: PositiveFloat = 0.05
    seed: Annotated[Integer, Field(ge=0, lt=MAX_SEED)] = 0

    @field_validator("planners")
    @classmethod
    def _known_planners(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if not value:
            raise ValueError("name at least one planner")
        for name in value:
            if name not in PLANNERS:
                raise ValueError(f"unknown planner {name!r}; use one of {', '.join(PLANNERS)}")
        return value


@dataclass(frozen=True)
class PlannerSummary:
    """One planner on one query, from the database.

    Args:
        experiment: The query's name.
        planner: Registry name.
        runs: Runs recorded.
        solved: Runs that reached the goal exactly.
        best_cost_mean: Mean best objective over the solved runs (``nan`` if none).
        time_mean_s: Mean run time (s).
        grid_optimum: The grid reference's objective for the query.
        ratio_mean: ``best_cost_mean / grid_optimum``.
        reached: Runs whose best cost came within the tolerance of the grid optimum.
        time_to_reach_s: Median over all runs of the first time the best cost was within
            the tolerance (s); ``inf`` when at least half the runs never got there.
    """

    experiment: str
    planner: str
    runs: int
    solved: int
    best_cost_mean: float
    time_mean_s: float
    grid_optimum: float
    ratio_mean: float
    reached: int
    time_to_reach_s: float


@dataclass(frozen=True)
class BenchmarkReport:
    """Where the benchmark went and what it found.

    Args:
        log_paths: One OMPL benchmark log per query.
        database: The Planner Arena SQLite database of all logs.
        summaries: One row per query and planner.
    """

    log_paths: tuple[Path, ...]
    database: Path
    summaries: tuple[PlannerSummary, ...]


def make_query(name: str, start: ArrayLike, goal: ArrayLike) -> Query:
    """A :class:`Query` with a checked name and ``(2,)`` end points."""
    if not name or not all(ch.isalnum() or ch in "_-" for ch in name):
        raise InputError(
            f"experiment name {name!r} must be letters, digits, '_' or '-'", field="name"
        )
    s = np.asarray(start, dtype=float).reshape(-1)[:2].copy()
    g = np.asarray(goal, dtype=float).reshape(-1)[:2].copy()
    return Query(name, s, g)


def run_benchmark(
    grid: OccupancyGrid,
    queries: Sequence[Query],
    cost: ArrayLike | None,
    config: BenchmarkConfig,
    out_dir: str | Path,
    progress: Progress | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> BenchmarkReport:
    """Benchmark the configured planners on each query; write logs and the database.

    Args:
        grid: The map.
        queries: Start/goal queries; each becomes one experiment (one log).
        cost: ``(H, W)`` risk layer or ``None`` (as for :func:`planners.plan`).
        config: Planners, runs and limits.
        out_dir: Folder for ``<query>.log`` files and :data:`DATABASE_NAME` (replaced).
        progress: Called after every run with (runs done, runs in total).
        tolerance: Relative distance to the grid optimum counted as reaching it.

    Raises:
        InputError: Bad queries (as :func:`planners.plan`), cost layer or config.
    """
    if not queries:
        raise InputError("give at least one start/goal query", field="queries")
    cost_grid = CostGrid.build(grid, cost, config.weight, config.robot_radius_m)
    problems = [(q, cost_grid.check_endpoints(q.start, q.goal)) for q in queries]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    total = len(queries) * len(config.planners) * config.runs
    done = 0

    def count_run() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    logs, exact_costs = [], []
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(config.seed + 1)  # OMPL rejects a seed of 0
    try:
        for query, endpoints in problems:
            optimum = grid_plan(
                grid,
                query.start,
                query.goal,
                cost,
                weight=cost_grid.weight,
                robot_radius_m=config.robot_radius_m,
            ).objective
            log, costs = _benchmark_query(
                cost_grid, query, endpoints, optimum, config, out, count_run
            )
            logs.append(log)
            exact_costs.append(costs)
    finally:
        ou.setLogLevel(level)
    database = write_database(logs, out / DATABASE_NAME)
    _fill_best_costs(database, exact_costs)
    return BenchmarkReport(tuple(logs), database, summarise(database, tolerance))


def _benchmark_query(
    cost_grid: CostGrid,
    query: Query,
    endpoints: NDArray[np.float64],
    optimum: float,
    config: BenchmarkConfig,
    out: Path,
    count_run: Callable[[], None],
) -> tuple[Path, list[float | None]]:
    """One ``ompl.tools.Benchmark`` experiment: its log and each run's exact path cost."""
    ss, objective = simple_setup(cost_grid, endpoints, resolve_planner(config.planners[0]))
    costs: list[float | None] = []

    def after_run(planner: ob.Planner, _run: object) -> None:
        # The exact objective of the run's path, since FMT* logs no "best cost".
        pdef = planner.getProblemDefinition()
        exact = pdef.hasExactSolution()
        costs.append(pdef.getSolutionPath().cost(objective).value() if exact else None)
        count_run()

    bench = ot.Benchmark(ss, query.name)
    bench.addExperimentParameter("weight", "REAL", repr(cost_grid.weight))
    bench.addExperimentParameter("robot_radius_m", "REAL", repr(config.robot_radius_m))
    bench.addExperimentParameter("grid_optimum", "REAL", repr(optimum))
    for name in config.planners:
        bench.addPlannerAllocator(_named_allocator(name))
    bench.setPostRunEvent(after_run)
    request = ot.Request(
        config.time_limit_s,
        config.memory_limit_mb,
        config.runs,
        config.update_interval_s,
        False,  # displayProgress
        False,  # saveConsoleOutput
        False,  # simplify: it ignores the custom cost
    )
    bench.benchmark(request)
    log = out / f"{query.name}.log"
    bench.saveResultsToFile(str(log))
    return log, costs


def _fill_best_costs(database: Path, exact_costs: list[list[float | None]]) -> None:
    """Set ``runs.best_cost`` where the planner logged none (FMT*) to the run's exact cost.

    Runs are stored in log order (planner by planner, run by run), the order of the
    post-run events that recorded ``exact_costs`` (one list per experiment).
    """
    with contextlib.closing(sqlite3.connect(str(database))) as con:
        columns = {row[1] for row in con.execute("PRAGMA table_info(runs)")}
        if "best_cost" not in columns:
            con.execute("ALTER TABLE runs ADD best_cost REAL")
        experiments = [r[0] for r in con.execute("SELECT id FROM experiments ORDER BY id")]
        for experiment_id, costs in zip(experiments, exact_costs, strict=True):
            run_ids = con.execute(
                "SELECT id FROM runs WHERE experimentid = ? ORDER BY id", (experiment_id,)
            ).fetchall()
            con.executemany(
                "UPDATE runs SET best_cost = ? WHERE id = ? AND best_cost IS NULL",
                [(c, run_id) for (run_id,), c in zip(run_ids, costs, strict=True)],
            )
        con.commit()


def _named_allocator(name: str) -> Callable:
    """An allocator of the registry planner ``name``, named so the log shows the registry key."""
    spec = PLANNERS[name]

    def allocate(si: object) -> object:
        planner = spec.make(si)
        planner.setName(name)
        return planner

    return allocate


def write_database(log_paths: Sequence[str | Path], database: str | Path) -> Path:
    """Convert OMPL benchmark logs into a (new) Planner Arena SQLite database.

    Uses the parser the ompl wheel ships (``ompl.tools.readBenchmarkLog`` and
    ``computeViews``, what ``ompl_benchmark_statistics.py LOG... -d DB`` runs); its progress
    messages are swallowed.
    """
    database = Path(database)
    missing = [str(p) for p in log_paths if not Path(p).is_file()]
    if missing:
        raise InputError(f"benchmark log {missing[0]!r} not found", field="log")
    database.unlink(missing_ok=True)
    with contextlib.redirect_stdout(io.StringIO()):
        ot.readBenchmarkLog(str(database), [str(p) for p in log_paths], False)
        ot.computeViews(str(database), False)
    return database


def summarise(
    database: str | Path, tolerance: float = DEFAULT_TOLERANCE
) -> tuple[PlannerSummary, ...]:
    """Per experiment and planner: success, mean cost, ratio to the grid optimum, time to reach.

    Args:
        database: A database written by :func:`run_benchmark`.
        tolerance: A best cost within ``(1 + tolerance) * grid optimum`` counts as reached.
    """
    with contextlib.closing(sqlite3.connect(str(database))) as con:
        runs = con.execute(
            "SELECT e.name, e.grid_optimum, p.name, r.id, r.solved, r.best_cost, r.time "
            "FROM runs r JOIN experiments e ON r.experimentid = e.id "
            "JOIN plannerConfigs p ON r.plannerid = p.id ORDER BY e.id, p.id, r.id"
        ).fetchall()
        progress = con.execute(
            "SELECT runid, time, best_cost FROM progress ORDER BY runid, time"
        ).fetchall()
    optimum_of_run = {r[3]: float(r[1]) for r in runs}
    first_reach: dict[int, float] = {}
    for run_id, t, best in progress:
        reached = best is not None and best <= (1.0 + tolerance) * optimum_of_run[run_id]
        if reached and run_id not in first_reach:
            first_reach[run_id] = t
    groups: dict[tuple[str, str], list] = {}
    for row in runs:
        groups.setdefault((row[0], row[2]), []).append(row)
    out = []
    for (experiment, planner), rows in groups.items():
        optimum = float(rows[0][1])
        solved = [r for r in rows if r[4]]
        costs = [r[5] for r in solved if r[5] is not None]
        reach = [_time_to_reach(row, first_reach, (1.0 + tolerance) * optimum) for row in rows]
        mean_cost = float(np.mean(costs)) if costs else math.nan
        out.append(
            PlannerSummary(
                experiment=experiment,
                planner=planner.removeprefix(PLANNER_PREFIX),
                runs=len(rows),
                solved=len(solved),
                best_cost_mean=mean_cost,
                time_mean_s=float(np.mean([r[6] for r in rows])),
                grid_optimum=optimum,
                ratio_mean=mean_cost / optimum,
                reached=sum(math.isfinite(t) for t in reach),
                time_to_reach_s=float(np.median(reach)),
            )
        )
    return tuple(out)


def _time_to_reach(row: tuple, first_reach: dict[int, float], bound: float) -> float:
    """When a run's best cost first came under ``bound``: from its progress samples, or
    (planners without progress, e.g. FMT*) its end time if its final cost is under it."""
    _experiment, _optimum, _planner, run_id, solved, best, t = row
    if run_id in first_reach:
        return first_reach[run_id]
    if solved and best is not None and best <= bound:
        return float(t)
    return math.inf
