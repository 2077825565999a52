"""testbed compare: the table, JSON on stdout, bad options."""

from __future__ import annotations

import json

import pytest
from helpers import box_world, building_grid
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


@pytest.fixture(scope="module")
def map_file(tmp_path_factory):
    return building_grid().save(tmp_path_factory.mktemp("map") / "building.yaml")


@pytest.mark.slow
def test_cli_compare_samples_pairs_on_a_map(map_file, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    out = tmp_path / "c"
    args = ["compare", "--world", str(map_file), "--pairs", "random:1", "--seeds", "1"]
    result = CliRunner().invoke(app, [*args, "--lidar-range", "4", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "s0->g0" in result.output
    rows = (out / "summary.csv").read_text().splitlines()
    assert len(rows) == 3 and all(r.startswith("s0->g0,") for r in rows[1:])
    assert (out / "stats.json").exists() and (out / "paths.png").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--start", "3,6", "--goal", "11.5,4"], "field 'start': (3, 6) lies in unknown space"),
        (["--start", "3,2.5", "--goal", "0.95,2"], "field 'goal': (0.95, 2) lies in an occupied"),
        (["--start", "3,2.5", "--goal", "99,2"], "field 'goal': (99, 2) lies outside the map"),
        (["--start", "3,2.5"], "give --start and --goal together"),
        (["--start", "3,x", "--goal", "1,1"], "expected x,y or x,y,yaw"),
        (["--pairs", "random:0"], "random:N"),
    ],
)
def test_cli_compare_refuses_a_bad_start_or_goal_in_one_line(map_file, args, message):
    result = CliRunner().invoke(app, ["compare", "--world", str(map_file), *args])
    assert result.exit_code == 2
    assert message in result.output
    assert len(result.output.strip().splitlines()) == 1
