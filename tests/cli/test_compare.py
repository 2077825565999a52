"""testbed compare: the table, JSON on stdout, bad options."""

from __future__ import annotations

import json

import pytest
from helpers import box_world
from typer.testing import CliRunner

from testbed.cli.main import app


def _refuse(token: str) -> None:
    raise ValueError(f"non-standard JSON constant {token}")


@pytest.fixture(scope="module")
def room_file(tmp_path_factory):
    return box_world().save(tmp_path_factory.mktemp("room") / "room.yaml")


def test_cli_compare(room_file, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    result = CliRunner().invoke(
        app,
        [
            "compare",
            "--world",
            str(room_file),
            "--seeds",
            "1",
            "--lidar-range",
            "4",
            "--time-limit",
            "30",
            "--out",
            str(tmp_path / "c"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "risk-aware paths had lower mean APE rmse in" in result.output
    assert (tmp_path / "c" / "summary.csv").exists()
    bad = CliRunner().invoke(app, ["compare", "--world", str(room_file), "--pairs", "x"])
    assert bad.exit_code == 2 and "comma-separated" in bad.output


def test_cli_compare_json(room_file, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    args = ["compare", "--world", str(room_file), "--seeds", "1", "--lidar-range", "4"]
    result = CliRunner().invoke(
        app, [*args, "--time-limit", "30", "--json", "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout, parse_constant=_refuse)
    assert doc["stats"]["n_pairs"] == 1 and set(doc["stats"]["pairs"]) == {"start->goal"}
    test = doc["stats"]["paired_tests_shortest_minus_risk_aware"]["ape_rmse_m"]
    assert test["n"] == 1 and test["wilcoxon_p"] is None  # one run per planner: no test
