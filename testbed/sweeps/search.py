"""Search: the point of a sweep's ``search.fields`` that optimises an objective, by Optuna's TPE.

A search sweep (``search:`` in the spec, :class:`~testbed.sweeps.spec.SearchSpec`) tries
``trials`` points one after another. Trial ``n`` draws its values with a TPE sampler
seeded ``seed + n`` from the trials before it, makes that point's comparison (every pair,
both planners, every seed), runs those of its runs not yet in the database on the
workers (:mod:`~testbed.sweeps.dispatch`; the same warm workers for every trial, and the
shortest paths, which do not depend on the risk weight, are driven once for all trials),
and scores it (:func:`objective_values`): the mean of a metric over the point's runs of
one planner, plus a stated price per unit of path-length overhead over the shortest paths.

Storage: the trials are rows of our own ``search_trials`` table in the sweep's database
(:mod:`~testbed.sweeps.db`), next to their runs, rather than Optuna's RDB storage in the
same file: the runs table stays the one source of the numbers (a trial's value is
recomputed from its runs), the coordinator stays the only writer, and a database is read
by pandas or ``sqlite3`` alone, without SQLAlchemy or Optuna's schema. A search killed at
any moment resumes: the finished trials are given back to a fresh study
(``study.add_trial``), and since trial ``n``'s sampler is seeded ``seed + n`` and sees the
same history, the resumed search asks the same points as one never killed, and finds the
runs its interrupted trial had finished in the database.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from testbed.sweeps import db
from testbed.sweeps.dispatch import open_workers
from testbed.sweeps.report import length_overhead, read_sweep
from testbed.sweeps.run import Progress, RunWriter, prebuild_cost_maps, runs_of_point, worker_count
from testbed.sweeps.runs import now
from testbed.sweeps.spec import Objective, SearchRange, Sweep
from worlds.config import to_plain
from worlds.errors import InputError


@dataclass(frozen=True)
class SearchOutcome:
    """What :func:`run_search` did.

    Args:
        trials: Trials of the search, done now or before.
        resumed: Trials found done in the database.
        runs_done, runs_failed: Runs finished now, and runs that failed now.
        best_number: The best trial (``None``: no trial has a value).
        best_params: Its values of the searched fields.
        best_value: Its objective.
        wall_s: Wall-clock time of the trials done now (s).
    """

    trials: int
    resumed: int
    runs_done: int
    runs_failed: int
    best_number: int | None
    best_params: dict[str, Any]
    best_value: float | None
    wall_s: float


def run_search(
    sweep: Sweep,
    db_path: str | Path,
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    cache_dir: str | Path | None = None,
    progress: Progress | None = None,
) -> SearchOutcome:
    """Run a search sweep's trials not yet in the database (see the module docstring).

    Args:
        sweep: A validated sweep with ``search`` (:func:`~testbed.sweeps.spec.load_sweep`).
        db_path, workers, backend, address, cache_dir: As for
            :func:`~testbed.sweeps.run.run_sweep`.
        progress: Called as ``progress(trials done, runs failed, trials)``.

    Raises:
        InputError: No ``search`` in the sweep, Optuna not installed, or a backend error.
    """
    search = sweep.config.search
    if search is None:
        raise InputError("the sweep has no search", field="search", hint="use run_sweep")
    optuna = _optuna()
    n_workers = worker_count(backend, workers, address)
    distributions = {name: _distribution(optuna, r) for name, r in search.fields.items()}
    con = db.connect(db_path)
    try:
        done = db.trials(con, sweep.name)
        members = [m for n, params, _ in done for m in runs_of_point(sweep.point(n, params))[1]]
        db.register_sweep(con, sweep.name, to_plain(sweep.config), sweep.fields, members, now())
        study = optuna.create_study(direction=search.objective.direction)
        for _, params, value in done:
            study.add_trial(_finished_trial(optuna, params, distributions, value))
        t0 = time.perf_counter()
        runs_done = runs_failed = 0
        if progress is not None:
            progress(len(done), 0, search.trials)
        if len(done) < search.trials:
            with open_workers(backend, n_workers, address, cache_dir) as pool:
                for number in range(len(done), search.trials):
                    study.sampler = optuna.samplers.TPESampler(
                        seed=search.seed + number, n_startup_trials=search.startup_trials
                    )
                    trial = study.ask(distributions)
                    point = sweep.point(number, trial.params)
                    runs, point_members = runs_of_point(point)
                    db.add_members(con, sweep.name, point_members)
                    writer = RunWriter(con, {r.key: r for r in runs})
                    if len(writer.todo) > 1 and n_workers > 1 and address is None:
                        prebuild_cost_maps(writer.todo, cache_dir)
                    writer.run(pool)
                    runs_done, runs_failed = runs_done + writer.done, runs_failed + writer.failed
                    value = _trial_value(db_path, sweep.name, number, search.objective)
                    if value is None:
                        study.tell(trial, state=optuna.trial.TrialState.FAIL)
                    else:
                        study.tell(trial, value)
                    db.write_trial(con, sweep.name, number, trial.params, value, now())
                    if progress is not None:
                        progress(number + 1, runs_failed, search.trials)
        wall_s = time.perf_counter() - t0
    finally:
        con.close()
    scored = [t for t in study.trials if t.value is not None]
    best = (min if search.objective.direction == "minimize" else max)(
        scored, key=lambda t: t.value, default=None
    )
    return SearchOutcome(
        trials=search.trials,
        resumed=len(done),
        runs_done=runs_done,
        runs_failed=runs_failed,
        best_number=None if best is None else best.number,
        best_params={} if best is None else dict(best.params),
        best_value=None if best is None else float(best.value),
        wall_s=wall_s,
    )


def objective_values(frame: pd.DataFrame, fields: list[str], objective: Objective) -> pd.DataFrame:
    """The objective of every point of a sweep (a search's trials or a grid's points).

    Args:
        frame: The sweep's runs (:func:`~testbed.sweeps.report.read_sweep`).
        fields: Its swept fields.
        objective: The objective.

    Returns:
        One row per point, in point order: ``point``, each field's value, ``value`` (NaN
        where no finished run of the objective's planner has the metric).
    """
    rows = []
    for point, runs in frame.groupby("point", sort=True):
        rows.append(
            {
                "point": int(point),
                **{f: runs[f].iloc[0] for f in fields},
                "value": _score(runs, objective),
            }
        )
    return pd.DataFrame(rows, columns=["point", *fields, "value"])


def _score(runs: pd.DataFrame, objective: Objective) -> float:
    """The objective over one point's runs (NaN where there is nothing to average)."""
    done = runs[runs.status == "done"]
    part = done[done.planner == objective.planner]
    value = float(pd.to_numeric(part[objective.metric], errors="coerce").mean())
    if objective.length_price:
        value += objective.length_price * length_overhead(part, done[done.planner == "shortest"])
    return value


def _trial_value(db_path: str | Path, name: str, number: int, objective: Objective) -> float | None:
    _, fields, frame = read_sweep(db_path, name)
    scored = objective_values(frame[frame.point == number], fields, objective)
    value = float(scored.value.iloc[0]) if len(scored) else float("nan")
    return None if value != value else value  # NaN: a failed trial


def _distribution(optuna: Any, spec: SearchRange) -> Any:
    """The Optuna distribution of a search range."""
    if spec.choices is not None:
        return optuna.distributions.CategoricalDistribution(spec.choices)
    if spec.type == "int":
        step = 1 if spec.step is None else int(spec.step)
        return optuna.distributions.IntDistribution(
            int(spec.low), int(spec.high), log=spec.log, step=step
        )
    return optuna.distributions.FloatDistribution(spec.low, spec.high, log=spec.log, step=spec.step)


def _finished_trial(
    optuna: Any, params: dict[str, Any], distributions: dict[str, Any], value: float | None
) -> Any:
    """A trial read back from the database, for a resumed study."""
    state = optuna.trial.TrialState.COMPLETE if value is not None else optuna.trial.TrialState.FAIL
    return optuna.trial.create_trial(
        params=params, distributions=distributions, value=value, state=state
    )


def _optuna() -> Any:
    try:
        import optuna
    except ImportError:
        raise InputError(
            "a search needs Optuna", field="search", hint="pip install -e '.[search]'"
        ) from None
    # Optuna logs every trial at INFO; the sweep's progress bar and report say the same.
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna
