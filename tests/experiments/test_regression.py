"""Regression tests on localisation error: every shipped scenario stays within its bound."""

from __future__ import annotations

import dataclasses

import pytest
import yaml
from helpers import write_tiny_bounds

from testbed.experiments.regression import (
    Check,
    check_scenario,
    load_bounds,
    run_regression,
    write_bounds,
)
from worlds.errors import InputError

SHIPPED = load_bounds()


@pytest.mark.parametrize("scenario", SHIPPED.scenarios, ids=lambda s: s.name)
def test_shipped_scenario_within_its_bound(scenario):
    assert None not in scenario.recorded.values(), "record it: testbed regress --update"
    check = check_scenario(SHIPPED, scenario)
    assert check.outcome == "reached"
    for metric, limit in check.limits.items():
        assert check.measured[metric] <= limit, (metric, check.measured[metric], limit)


def test_the_cropped_lidar_scenario_is_the_worst():
    # The 6 m lidar is there to provoke errors; its bound must stay the loosest, or the
    # scenario no longer tests what it is named after.
    rmse = {s.name: s.recorded["ape_rmse_m"] for s in SHIPPED.scenarios}
    assert max(rmse, key=rmse.get) == "warehouse-tour-6m-lidar"


@pytest.fixture
def tiny_bounds(tmp_path):
    return write_tiny_bounds(tmp_path)


def test_update_records_what_check_measures(tiny_bounds):
    bounds = load_bounds(tiny_bounds)
    checks = run_regression(bounds)
    assert not checks[0].passed  # nothing recorded yet
    write_bounds(bounds, checks)
    again = load_bounds(tiny_bounds)
    recorded = again.scenarios[0].recorded
    for metric, value in checks[0].measured.items():
        assert value <= recorded[metric] < value + 0.001  # rounded up to the mm
    assert run_regression(again)[0].passed  # deterministic: the new record passes


def test_a_tightened_bound_fails(tiny_bounds):
    bounds = load_bounds(tiny_bounds)
    write_bounds(bounds, run_regression(bounds))
    bounds = load_bounds(tiny_bounds)
    check = run_regression(bounds)[0]
    strict = dataclasses.replace(check, limits={m: v * 0.5 for m, v in check.measured.items()})
    assert isinstance(strict, Check) and not strict.passed


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"scenarios": {"a": {"config": {}, "ape_rmse": 0.1}}}, "scenarios.a.ape_rmse"),
        ({"scenarios": {"a": {"config": {"mcl": {"z_hit": -1}}}}}, "scenarios.a.config.mcl"),
        ({"tolerance": {"relative": -0.1}, "scenarios": {}}, "tolerance.relative"),
        ({"scenarios": {"a": {"config": {}, "ape_max_m": -1.0}}}, "scenarios.a.ape_max_m"),
    ],
)
def test_bad_bounds_file_names_the_field(tmp_path, doc, field):
    path = tmp_path / "b.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match=field) as info:
        load_bounds(path)
    assert str(path) in str(info.value)


def test_unknown_scenario_name(tiny_bounds):
    with pytest.raises(InputError, match="unknown scenario 'nope'"):
        run_regression(load_bounds(tiny_bounds), ["nope"])
