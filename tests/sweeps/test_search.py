"""Search sweeps: spec errors, a search stopped and resumed asks the points of one never
stopped, the objective's arithmetic, the report's history and best trial."""

from __future__ import annotations

import math
import sqlite3

import pandas as pd
import pytest
from helpers import tiny_sweep

from testbed.sweeps.report import build_report, read_sweep, save_report
from testbed.sweeps.search import objective_values, run_search
from testbed.sweeps.spec import Objective, sweep_from_mapping
from worlds.errors import InputError

PRICE = 0.5


def search_spec(room_file, trials: int) -> dict:
    """The tiny sweep's base (one seed) with the risk weight searched over [0, 8]."""
    doc = tiny_sweep(room_file, name="search", seeds=1)
    del doc["grid"]
    doc["search"] = {
        "fields": {"planner.weight": {"low": 0, "high": 8}},
        "objective": {"metric": "ape_rmse_m", "length_price": PRICE},
        "trials": trials,
        "startup_trials": 2,
    }
    return doc


def trial_rows(path) -> list[tuple]:
    with sqlite3.connect(path) as con:
        return con.execute("SELECT number, params, value FROM search_trials ORDER BY 1").fetchall()


@pytest.mark.parametrize(
    ("search", "field"),
    [
        ({"fields": {}}, "search.fields"),
        ({"fields": {"planner.wieght": {"low": 0, "high": 1}}}, "search.fields.planner.wieght"),
        ({"fields": {"planner.weight": {"low": 2, "high": 1}}}, "search.fields.planner.weight"),
        ({"fields": {"planner.weight": {"lo": 0, "high": 1}}}, "search.fields.planner.weight.lo"),
        ({"fields": {"planner.weight": {"low": -1, "high": 1}}}, "search.fields.planner.weight"),
        ({"fields": {"planner.weight": 3}}, "search.fields.planner.weight"),
        (
            {"fields": {"planner.weight": {"low": 0, "high": 1}}, "objective": {"metric": "x"}},
            "search.objective.metric",
        ),
        (
            {"fields": {"planner.weight": {"low": 0, "high": 1}}, "objective": {"direction": "up"}},
            "search.objective.direction",
        ),
    ],
)
def test_bad_searches_name_the_field(room_file, search, field):
    doc = search_spec(room_file, 2)
    doc["search"] = search
    with pytest.raises(InputError) as err:
        sweep_from_mapping(doc, source="s.yaml")
    assert err.value.field == field and err.value.source == "s.yaml"


def test_a_grid_and_a_search_together_are_refused(room_file):
    doc = {**search_spec(room_file, 2), "grid": {"planner.weight": [1]}}
    with pytest.raises(InputError) as err:
        sweep_from_mapping(doc)
    assert err.value.field == "search"


@pytest.mark.slow
def test_a_stopped_search_resumes_to_the_trials_of_one_never_stopped(
    room_file, cache_dir, tmp_path
):
    pytest.importorskip("optuna")

    def search(trials, db):
        spec = sweep_from_mapping(search_spec(room_file, trials))
        return run_search(spec, tmp_path / db, 1, cache_dir=cache_dir)

    whole = search(3, "a.db")
    first = search(2, "b.db")  # stopped after two trials
    resumed = search(3, "b.db")
    assert (first.resumed, resumed.resumed, whole.trials) == (0, 2, 3)
    # One shortest run serves every weight: 1 + 3 risk-aware runs, whichever way.
    assert whole.runs_done == first.runs_done + resumed.runs_done == 4
    assert trial_rows(tmp_path / "a.db") == trial_rows(tmp_path / "b.db")
    assert (resumed.best_number, resumed.best_params) == (whole.best_number, whole.best_params)
    assert len({params for _, params, _ in trial_rows(tmp_path / "a.db")}) == 3

    # The trial's value is the objective over its runs: mean APE rmse of the risk-aware
    # run plus the price times its path's length overhead over the shortest.
    _, _, frame = read_sweep(tmp_path / "a.db")
    best = frame[frame.point == whole.best_number].set_index("planner")
    overhead = best.path_length_m["risk_aware"] / best.path_length_m["shortest"] - 1.0
    expected = best.ape_rmse_m["risk_aware"] + PRICE * overhead
    assert math.isclose(whole.best_value, expected, rel_tol=1e-12)
    values = [v for _, _, v in trial_rows(tmp_path / "a.db")]
    assert whole.best_value == min(values)

    report = build_report(tmp_path / "a.db")
    assert list(report.trials.number) == [0, 1, 2]
    assert report.trials.best_so_far.is_monotonic_decreasing
    assert int(report.best_trial.number) == whole.best_number
    out = save_report(report, tmp_path / "report")
    assert len(pd.read_csv(out / "trials.csv")) == 3
    assert (out / "search.png").stat().st_size > 5_000


def test_objective_values_score_grid_points_alike():
    """Two points: the objective averages the metric and prices the overhead per point."""
    frame = pd.DataFrame(
        {
            "point": [0, 0, 0, 1, 1, 1],
            "planner.weight": [1, 1, 1, 4, 4, 4],
            "planner": ["shortest", "risk_aware", "risk_aware"] * 2,
            "pair": ["a"] * 6,
            "status": ["done"] * 5 + ["failed"],
            "ape_rmse_m": [0.3, 0.2, 0.4, 0.3, 0.1, None],
            "path_length_m": [10.0, 11.0, 11.0, 10.0, 12.0, None],
        }
    )
    scored = objective_values(frame, ["planner.weight"], Objective(length_price=1.0))
    assert list(scored.point) == [0, 1] and list(scored["planner.weight"]) == [1, 4]
    assert scored.value.tolist() == pytest.approx([0.3 + 0.1, 0.1 + 0.2], rel=1e-12)
