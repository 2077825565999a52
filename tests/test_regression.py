"""Regression tests on localisation error: every shipped scenario stays within its bound."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml
from helpers import box_world
from typer.testing import CliRunner

from testbed.cli.main import app
from testbed.experiments.regression import (
    Check,
    check_scenario,
    load_bounds,
    run_regression,
    write_bounds,
)
from worlds.errors import InputError
from worlds.se2 import Pose2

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
    """A bounds file with one fast scenario in a 10 m room, not yet recorded."""
    w = box_world()
    w = dataclasses.replace(
        w,
        waypoints={**w.waypoints, "east": Pose2(9.0, 1.0, -np.pi / 2.0)},
        routes={"ell": ("start", "mid", "goal", "east")},
    )
    world_file = w.save(tmp_path / "room.yaml")
    doc = {
        "tolerance": {"relative": 0.1, "absolute_m": 0.0},
        "scenarios": {
            "room": {
                "config": {
                    "world": str(world_file),
                    "seed": 2,
                    "lidar": {"beams": 90},
                    "mcl": {"min_particles": 200, "max_particles": 300},
                }
            }
        },
    }
    path = tmp_path / "bounds.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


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


runner = CliRunner()


def test_cli_regress_update_then_pass(tiny_bounds):
    first = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds)])
    assert first.exit_code == 1 and "unrecorded" in first.output
    update = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds), "--update"])
    assert update.exit_code == 0 and "re-recorded 1" in update.output
    check = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds)])
    assert check.exit_code == 0 and "pass" in check.output, check.output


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
