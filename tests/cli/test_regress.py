"""testbed regress: record, pass, JSON on stdout, exit status on failure."""

from __future__ import annotations

import json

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


def test_cli_regress_update_then_pass(tiny_bounds):
    first = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds)])
    assert first.exit_code == 1 and "unrecorded" in first.output
    update = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds), "--update"])
    assert update.exit_code == 0 and "re-recorded 1" in update.output
    check = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds)])
    assert check.exit_code == 0 and "pass" in check.output, check.output


def test_cli_regress_json_reports_every_scenario_and_keeps_the_exit_status(tiny_bounds):
    result = runner.invoke(app, ["regress", "--bounds", str(tiny_bounds), "--json"])
    assert result.exit_code == 1  # unrecorded: not a pass
    doc = json.loads(result.stdout, parse_constant=_refuse)
    assert doc["passed"] is False and doc["rerecorded"] is None
    (scenario,) = doc["scenarios"]
    assert scenario["name"] == "room" and scenario["limits"]["ape_rmse_m"] is None
    assert 0.0 < scenario["measured"]["ape_rmse_m"] < 0.15
