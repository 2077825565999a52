"""testbed regress: record, pass, JUnit, a user's localiser, JSON, exit status 1 and 2."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import pytest
from helpers import write_tiny_bounds
from typer.testing import CliRunner

from testbed.cli.main import app

runner = CliRunner()


@pytest.fixture
def tiny_bounds(tmp_path):
    return write_tiny_bounds(tmp_path)


def _refuse(token: str) -> None:
    raise ValueError(f"non-standard JSON constant {token}")


def test_cli_regress_json_then_update_then_pass_with_a_junit_report(tiny_bounds, tmp_path):
    first = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds), "--json"])
    assert first.exit_code == 1  # unrecorded: not a pass
    doc = json.loads(first.stdout, parse_constant=_refuse)
    assert doc["passed"] is False and doc["rerecorded"] is None and doc["seeds"] == 3
    (check,) = doc["checks"]
    assert check["scenario"] == "room" and check["limits"] is None
    assert len(check["outcomes"]) == 3 and "not recorded" in check["regressions"][0]
    low, high = check["median_interval_95"]["ape_rmse_m"]
    assert 0.0 < low <= check["measured"]["ape_rmse_m"]["median"] <= high < 0.15
    update = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds), "--update"])
    assert update.exit_code == 0 and "re-recorded 1" in update.output
    report = tmp_path / "report.xml"
    check = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds), "--junit", str(report)])
    assert check.exit_code == 0 and "pass" in check.output, check.output
    (case,) = ET.parse(report).getroot().iter("testcase")
    assert case.get("name") == "room" and case.find("failure") is None


def test_cli_regress_a_user_localiser_from_its_import_string(tiny_bounds, tmp_path):
    # The CI recipe of the README: record the user's class once, then check it.
    args = ["regress", "--bounds", str(tiny_bounds), "--localiser", "helpers:DeadReckoning"]
    assert runner.invoke(app, [*args, "--update"]).exit_code == 0
    report = tmp_path / "report.xml"
    result = runner.invoke(app, [*args, "--junit", str(report), "--json"])
    assert result.exit_code == 0, result.output
    (check,) = json.loads(result.stdout, parse_constant=_refuse)["checks"]
    assert check["localiser"] == "helpers:DeadReckoning" and check["passed"]
    (case,) = ET.parse(report).getroot().iter("testcase")
    assert case.get("classname") == "regress.helpers:DeadReckoning"


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--localiser", "nope"], "unknown localiser 'nope'"),
        (["--localiser", "helpers:NotALocaliser"], "does not implement the localiser protocol"),
        (["--scenario", "nope"], "unknown scenario 'nope'"),
    ],
)
def test_cli_regress_bad_input_is_one_line_and_exit_2(tiny_bounds, args, words):
    result = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds), *args])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], result.output


def test_cli_regress_bad_bounds_file_exit_2(tmp_path):
    bad = tmp_path / "b.yaml"
    bad.write_text("scenarios: {a: {config: {}, ape_rmse: 1}}\n")
    result = runner.invoke(app, ["regress", "--bounds", str(bad)])
    assert result.exit_code == 2 and "scenarios.a.ape_rmse" in result.output
