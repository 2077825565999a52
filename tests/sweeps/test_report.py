"""The sweep report on a database of known rows: group statistics, paired tests, the front
and its knee."""

from __future__ import annotations

import math

import pytest

from testbed.sweeps import db as sweep_db
from testbed.sweeps.report import build_report, save_report
from worlds.errors import InputError

# Risk weight -> (mean APE rmse of its risk-aware runs, path length): a front whose knee
# is at weight 1 (0.52 of the 0.56 m the front can take off, 93 %, for 5 % length), with
# weight 8 dominated.
CURVE = {
    0.0: (1.0, 10.0),
    0.5: (0.8, 10.2),
    1.0: (0.48, 10.5),
    2.0: (0.45, 12.0),
    4.0: (0.44, 15.0),
}
DOMINATED = {8.0: (0.6, 16.0)}


def _row(key, weight, seed, error, length):
    row = dict.fromkeys(sweep_db._RUN_COLUMNS)
    row.update(
        key=key,
        world="w",
        pair="a->b",
        seed=seed,
        weight=weight,
        lidar_range_m=6.0,
        status="done",
        config="{}",
        success=1,
        collisions=0,
        outcome="reached",
        path_length_m=length,
        ape_rmse_m=error,
        ape_mean_m=error,
        ape_max_m=2 * error,
        planning_time_s=0.1,
        cost_integral=1.0,
        time_to_goal_s=10.0,
    )
    return row


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "runs.db"
    con = sweep_db.connect(path)
    members = []
    for point, (weight, (error, length)) in enumerate({**CURVE, **DOMINATED}.items()):
        for seed, noise in enumerate((-0.01, 0.01)):
            # As in a sweep, a risk weight of 0 drives the shortest path: the same run.
            short = f"s{seed}"
            risk = short if weight == 0.0 else f"r{weight}-{seed}"
            sweep_db.write_run(con, _row(short, 0.0, seed, 1.0 + noise, 10.0))
            sweep_db.write_run(con, _row(risk, weight, seed, error + 2 * noise, length))
            values = {"planner.weight": weight}
            members += [
                sweep_db.Member(point, values, "shortest", "a->b", seed, short),
                sweep_db.Member(point, values, "risk_aware", "a->b", seed, risk),
            ]
    sweep_db.register_sweep(con, "s", {}, ["planner.weight"], members, "2026-01-01T00:00:00")
    con.close()
    return path


def test_groups_by_swept_value_and_planner(db):
    report = build_report(db)
    assert report.sweep == "s" and report.fields == ("planner.weight",)
    assert report.n_runs == 2 + 2 * 5 and report.n_failed == 0  # weight 0 is the shortest run
    assert len(report.groups) == 2 * 6
    by = {(g.values["planner.weight"], g.planner): g for g in report.groups}
    g = by[1.0, "risk_aware"]
    assert g.runs == 2 and math.isclose(g.ape_rmse_mean_m, 0.48)
    assert math.isclose(g.ape_rmse_median_m, 0.48) and math.isclose(g.length_overhead, 0.05)
    assert g.success_rate == 1.0 and g.collisions == 0
    # Two (pair, seed) pairs, both with less error on the risk-aware path (by 0.53 and
    # 0.51 m): the smallest one-sided Wilcoxon p of two differences, 1/4.
    assert math.isclose(g.wilcoxon_p, 0.25)
    assert by[1.0, "shortest"].wilcoxon_p is None and by[0.0, "risk_aware"].wilcoxon_p is None


def test_front_and_knee(db, tmp_path):
    report = build_report(db, "s")
    on_front = {p.weight for p in report.front if p.on_front}
    assert on_front == set(CURVE)
    (knee,) = report.knees
    assert knee.weight == 1.0 and (knee.world, knee.lidar_range_m) == ("w", 6.0)
    out = save_report(report, tmp_path / "rep")
    for name in ("groups.csv", "runs.csv", "pareto.csv", "pareto.png"):
        assert (out / name).stat().st_size > 0


def test_unknown_sweep(db):
    with pytest.raises(InputError, match="no sweep 'nope'"):
        build_report(db, "nope")
