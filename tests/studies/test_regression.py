"""Statistical regression tests: every shipped scenario within its bounds, medians over seeds,
bootstrap intervals, JUnit reports, bad bounds files."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml
from helpers import write_tiny_bounds

from testbed.studies.regression import (
    Run,
    bootstrap_median_interval,
    check_runs,
    load_bounds,
    run_regression,
    summarise,
    write_bounds,
)
from testbed.studies.regression_junit import write_junit
from worlds.errors import InputError

SHIPPED = load_bounds()
SHIPPED_CHECKS = [(s, loc) for s in SHIPPED.scenarios for loc in s.recorded]


@pytest.mark.parametrize(
    ("scenario", "localiser"), SHIPPED_CHECKS, ids=[f"{s.name}-{loc}" for s, loc in SHIPPED_CHECKS]
)
def test_shipped_scenario_first_seed_within_its_recorded_worst(scenario, localiser):
    # The full check runs every seed (testbed regress); here the first seed, which the
    # record includes, so a deterministic run stays within the tolerance of the worst seed.
    config = scenario.seed_configs(1, localiser)[0]
    (check,) = run_regression(
        dataclasses.replace(SHIPPED, seeds=1, scenarios=(scenario,)), localisers=[localiser]
    )
    record = scenario.recorded[localiser]
    assert check.runs[0].seed == config.seed
    for metric in scenario.metrics:
        worst = record.stats[metric]["worst"]
        assert check.runs[0].measured[metric] <= SHIPPED.limit(worst), metric


def test_both_built_in_localisers_have_bounds_for_every_shipped_scenario():
    assert SHIPPED.seeds == 5
    for s in SHIPPED.scenarios:
        assert {"mcl", "icp_ekf"} <= set(s.recorded), s.name
    # Real data among them: the ACES raw log, scored by the SLAM benchmark's relations.
    (aces,) = [s for s in SHIPPED.scenarios if s.replay is not None]
    assert aces.metrics == ("relations_trans_m", "relations_rot_deg")


def test_the_cropped_lidar_scenario_is_the_worst_for_mcl():
    # The 6 m lidar is there to provoke errors; its bound must stay the loosest, or the
    # scenario no longer tests what it is named after.
    rmse = {
        s.name: s.recorded["mcl"].stats["ape_rmse_m"]["median"]
        for s in SHIPPED.scenarios
        if s.replay is None
    }
    assert max(rmse, key=rmse.get) == "warehouse-tour-6m-lidar"


@pytest.fixture
def tiny_bounds(tmp_path):
    return write_tiny_bounds(tmp_path)


def test_update_records_what_check_measures_and_workers_do_not_change_it(tiny_bounds):
    bounds = load_bounds(tiny_bounds)
    (check,) = run_regression(bounds)
    assert not check.passed and not check.recorded  # nothing recorded yet
    assert [r.seed for r in check.runs] == [2, 3, 4]  # the config's seed and the next two
    rmse = [r.measured["ape_rmse_m"] for r in check.runs]
    assert check.measured.stats["ape_rmse_m"]["median"] == pytest.approx(np.median(rmse))
    write_bounds(bounds, [check])
    again = load_bounds(tiny_bounds)
    record = again.scenarios[0].recorded["mcl"]
    for metric, stats in check.measured.stats.items():
        for name, value in stats.items():
            assert value <= record.stats[metric][name] < value + 0.001  # rounded up to the mm
    (rerun,) = run_regression(again, workers=2)
    assert rerun.passed  # deterministic whatever the worker count: the new record passes
    assert [r.measured for r in rerun.runs] == [r.measured for r in check.runs]


def _runs(rmse, max_m=None, outcome="reached"):
    max_m = [3.0 * v for v in rmse] if max_m is None else max_m
    return tuple(
        Run(k, {"ape_rmse_m": r, "ape_max_m": m}, outcome, 1.0)
        for k, (r, m) in enumerate(zip(rmse, max_m, strict=True))
    )


@pytest.fixture
def recorded(tiny_bounds):
    """The tiny bounds with a record of five seeds at rmse 0.1 m (max 0.3 m)."""
    bounds = dataclasses.replace(load_bounds(tiny_bounds), seeds=5)
    base = check_runs(bounds, bounds.scenarios[0], "mcl", _runs([0.1] * 5))
    write_bounds(bounds, [base])
    bounds = dataclasses.replace(load_bounds(tiny_bounds), seeds=5)
    return bounds, bounds.scenarios[0]


def test_one_chaotic_seed_does_not_regress_but_a_shifted_median_does(recorded):
    bounds, scenario = recorded  # limit on the median rmse: 0.1 * 1.1 = 0.11 m
    chaotic = check_runs(bounds, scenario, "mcl", _runs([0.1, 0.1, 0.1, 0.1, 0.9], [0.3] * 5))
    assert chaotic.passed, chaotic.regressions
    assert chaotic.measured.stats["ape_rmse_m"]["p90"] > 0.5  # the p90 sees it
    shifted = check_runs(bounds, scenario, "mcl", _runs([0.1, 0.1, 0.12, 0.13, 0.13]))
    assert not shifted.passed
    assert any("median ape_rmse_m 0.120" in r for r in shifted.regressions)


def test_failures_beyond_the_tolerance_regress(recorded):
    bounds, scenario = recorded  # failure rate 0 recorded, tolerance 0.2
    one = _runs([0.1] * 4) + _runs([0.1], outcome="collided")
    assert check_runs(bounds, scenario, "mcl", one).passed  # 1 of 5: within 0.2
    two = _runs([0.1] * 3) + _runs([0.1, 0.1], [0.3, 5.0])[1:] + _runs([0.1], outcome="stuck")
    check = check_runs(bounds, scenario, "mcl", two)
    assert check.measured.failure_rate == pytest.approx(0.4)
    assert not check.passed and "failure rate 0.40 > bound 0.20" in check.regressions


def test_summarise_and_the_bootstrap_interval_of_the_median():
    record = summarise(_runs([0.5, 0.1, 0.3, 0.2, 0.4]), failure_m=1.0)
    assert record.stats["ape_rmse_m"]["median"] == pytest.approx(0.3)
    assert record.stats["ape_rmse_m"]["worst"] == pytest.approx(0.5)
    assert record.stats["ape_rmse_m"]["p90"] == pytest.approx(0.46)
    assert record.stats["ape_max_m"]["worst"] == pytest.approx(1.5)
    assert record.failure_rate == pytest.approx(0.4)  # max 1.5 and 1.2 m > failure_m
    values = [0.5, 0.1, 0.3, 0.2, 0.4]
    low, high = bootstrap_median_interval(values)
    assert 0.1 <= low < 0.3 < high <= 0.5
    assert bootstrap_median_interval(values) == (low, high)  # seeded
    assert bootstrap_median_interval([0.2] * 5) == (0.2, 0.2)


def test_junit_report_has_a_case_per_check_and_a_failure_per_regression(recorded, tmp_path):
    bounds, scenario = recorded
    good = check_runs(bounds, scenario, "mcl", _runs([0.1] * 5))
    bad = check_runs(bounds, scenario, "mcl", _runs([0.3] * 5))
    unrecorded = check_runs(bounds, scenario, "icp_ekf", _runs([0.1] * 5))
    root = ET.parse(write_junit([good, bad, unrecorded], tmp_path / "r" / "junit.xml")).getroot()
    (suite,) = root.findall("testsuite")
    assert suite.get("tests") == "3" and suite.get("failures") == "2"
    cases = suite.findall("testcase")
    assert [c.get("classname") for c in cases] == ["regress.mcl", "regress.mcl", "regress.icp_ekf"]
    assert [c.find("failure") is None for c in cases] == [True, False, False]
    assert "median ape_rmse_m 0.300 m > bound 0.110 m" in cases[1].find("failure").get("message")


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"scenarios": {"a": {"config": {}, "ape_rmse": 0.1}}}, "scenarios.a.ape_rmse"),
        ({"scenarios": {"a": {"config": {"mcl": {"z_hit": -1}}}}}, "scenarios.a.config.mcl"),
        ({"tolerance": {"relative": -0.1}, "scenarios": {}}, "tolerance.relative"),
        ({"seeds": 0, "scenarios": {}}, "seeds"),
        (
            {"scenarios": {"a": {"config": {}, "recorded": {"mcl": {"failure_rate": 2}}}}},
            "scenarios.a.recorded.mcl",
        ),
    ],
)
def test_bad_bounds_file_names_the_field(tmp_path, doc, field):
    path = tmp_path / "b.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match=field) as info:
        load_bounds(path)
    assert str(path) in str(info.value)


def test_unknown_scenario_or_localiser(tiny_bounds):
    with pytest.raises(InputError, match="unknown scenario 'nope'"):
        run_regression(load_bounds(tiny_bounds), ["nope"])
    with pytest.raises(InputError, match="unknown localiser 'nope'"):
        run_regression(load_bounds(tiny_bounds), localisers=["nope"])
