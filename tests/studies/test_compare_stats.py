"""The comparison's statistics with the third planner and with people: known rows."""

from __future__ import annotations

import json

import pytest

from testbed.experiments.spec import PlannerSpec
from testbed.studies.compare import CompareConfig, kind_planner, planner_kinds
from testbed.studies.compare_stats import SocialRow, SummaryRow, comparison_stats, social_stats
from worlds.records import dumps

KINDS = ("shortest", "risk_aware", "risk_dynamics")
LENGTHS = {"shortest": 10.0, "risk_aware": 12.0, "risk_dynamics": 13.0}


def _row(pair, kind, seed, ape):
    return SummaryRow(
        pair=pair,
        planner=kind,
        seed=seed,
        success=True,
        path_length_m=LENGTHS[kind],
        planning_time_s=0.1,
        cost_integral=1.0,
        ape_rmse_m=ape,
        ape_mean_m=ape,
        ape_max_m=2 * ape,
        time_to_goal_s=20.0,
        collisions=0,
        outcome="reached",
    )


def _social(pair, kind, seed, intrusion, contacts, gap):
    return SocialRow(pair, kind, seed, intrusion, intrusion / 2, contacts, gap)


# Per (pair, seed): intrusion time of shortest, risk_aware, risk_dynamics.
INTRUSIONS = {
    ("p0", 0): (9.0, 6.0, 1.0),
    ("p0", 1): (8.0, 7.0, 2.0),
    ("p1", 0): (5.0, 4.0, 0.5),
    ("p1", 1): (7.0, 3.0, 0.0),
    ("p2", 0): (6.0, 6.5, 1.5),
    ("p2", 1): (4.0, 5.0, 1.0),
}


def _rows():
    rows, social = [], []
    for (pair, seed), values in INTRUSIONS.items():
        for kind, v in zip(KINDS, values, strict=True):
            rows.append(_row(pair, kind, seed, 0.1 * v))
            social.append(_social(pair, kind, seed, v, int(v > 5.0), 1.0 / (1.0 + v)))
    return rows, social


def test_the_third_planner_gets_its_lengths_and_paired_tests():
    rows, _ = _rows()
    stats = comparison_stats(rows)
    dyn = stats.risk_dynamics
    assert dyn is not None and stats.social is None
    assert dyn.length_overhead["p0"] == pytest.approx(0.3)
    assert dyn.length_overhead_over_risk_aware["p1"] == pytest.approx(13.0 / 12.0 - 1.0)
    assert dyn.pairs["p1"].ape_rmse_m == pytest.approx(0.025)
    test = dyn.paired_tests_risk_aware_minus_risk_dynamics["ape_rmse_m"]
    # risk_dynamics has the lower error in all six (pair, seed): the smallest one-sided
    # p-value of a six-pair signed-rank test, 1 / 2^6.
    assert test.n == 6 and test.wilcoxon_p == pytest.approx(1 / 64)
    # The two-planner statistics are those of the rows without the third planner.
    plain = comparison_stats([r for r in rows if r.planner != "risk_dynamics"])
    assert plain.risk_dynamics is None
    assert plain.document() == {k: v for k, v in stats.document().items() if k != "risk_dynamics"}
    assert set(plain.document()) == {
        "pairs",
        "risk_aware_lower_error_pairs",
        "n_pairs",
        "paired_tests_shortest_minus_risk_aware",
    }


def test_social_statistics_test_each_planner_against_the_map_of_dynamics():
    rows, social = _rows()
    stats = comparison_stats(rows, social)
    assert stats.social.reference == "risk_dynamics"
    by = stats.social.planners
    assert by["shortest"].intrusion_time_s == pytest.approx(39.0 / 6)
    assert by["risk_dynamics"].person_collisions == 0.0
    assert by["shortest"].drives_with_contact == pytest.approx(4 / 6)
    assert by["risk_dynamics"].min_person_distance_m == pytest.approx(1.0 / 3.0)
    tests = stats.social.paired_tests
    assert set(tests) == {"shortest", "risk_aware"}
    assert tests["risk_aware"]["intrusion_time_s"].wilcoxon_p == pytest.approx(1 / 64)
    assert tests["risk_aware"]["intrusion_time_s"].mean_difference == pytest.approx(
        (31.5 - 6.0) / 6
    )
    # Reversed: no evidence that the map of dynamics' paths intrude less.
    flipped = social_stats(social, ("risk_dynamics", "risk_aware"))
    assert flipped.paired_tests["risk_dynamics"]["intrusion_time_s"].wilcoxon_p > 0.9
    doc = json.loads(dumps(stats.document()))
    assert doc["social"]["paired_tests"]["shortest"]["person_collisions"]["n"] == 6


def test_without_a_map_the_social_tests_ask_about_the_risk_aware_paths():
    rows, social = _rows()
    two = [r for r in social if r.planner != "risk_dynamics"]
    stats = comparison_stats([r for r in rows if r.planner != "risk_dynamics"], two)
    assert stats.social.reference == "risk_aware"
    assert set(stats.social.paired_tests) == {"shortest"}


def test_a_map_of_dynamics_adds_the_third_planner_and_only_it_weighs_the_map():
    plain = CompareConfig()
    assert planner_kinds(plain) == ("shortest", "risk_aware")
    spec = PlannerSpec(dynamics_map="mod.npz", dynamics_weight=3.0)
    with_map = CompareConfig(planner=spec)
    assert planner_kinds(with_map) == KINDS
    assert kind_planner(with_map, "risk_dynamics").dynamics_weight == 3.0
    assert kind_planner(with_map, "risk_aware") == PlannerSpec()
    assert kind_planner(plain, "risk_aware") == plain.planner  # today's plans
