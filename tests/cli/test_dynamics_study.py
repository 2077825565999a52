"""``testbed dynamics-study``: a tiny study end to end on a room, and clear errors."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import typer
import yaml
from helpers import box_world
from typer.testing import CliRunner

from quality.dynamics.files import load_npz
from testbed.cli.dynamics_study import register


def _app():
    app = typer.Typer()
    register(app)
    return app


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """One pair of the room (start (1, 4) -> goal (9, 4)) with people walking its line."""
    folder = tmp_path_factory.mktemp("study")
    world = box_world().save(folder / "room.yaml")
    spec = {
        "world": str(world),
        "lidar": {"backend": "grid", "beams": 90, "max_range_m": 4.0},
        "mcl": {"min_particles": 200, "max_particles": 300},
        "actors": {"paths": [[[1.5, 4.0], [8.5, 4.0]]]},
        "planner": {"dynamics_weight": 8.0},
    }
    config = folder / "study.yaml"
    config.write_text(yaml.safe_dump(spec))
    args = ["--config", str(config), "--people", "3", "--seeds", "1", "--train-seeds", "100"]
    args += ["--weights", "2", "--out", str(folder / "out")]
    with pytest.MonkeyPatch.context() as mp:  # the layers' caches in the test's folder
        mp.setenv("XDG_CACHE_HOME", str(folder / "cache"))
        result = CliRunner().invoke(_app(), args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    return folder / "out", result.output


def test_the_map_of_dynamics_is_busiest_on_the_people_s_line(study):
    out, _ = study
    mod = load_npz(out / "dynamics.npz")
    (lane, corner), _ = mod.cells_of(np.array([[5.0, 4.0], [5.0, 1.0]]))
    assert mod.intensity[tuple(lane)] > 0.0 == mod.intensity[tuple(corner)]


def test_every_planner_is_driven_and_the_map_keeps_risk_dynamics_out_of_the_busy_cells(study):
    out, output = study
    with (out / "drives.csv").open() as f:
        drives = list(csv.DictReader(f))
    kinds = [(d["planner"], float(d["dynamics_weight"])) for d in drives]
    assert kinds == [("shortest", 0), ("risk_aware", 0), ("risk_dynamics", 8), ("risk_dynamics", 2)]
    busy = {k: float(d["busy_time_s"]) for k, d in zip(kinds, drives, strict=True)}
    assert busy[("risk_dynamics", 8)] < busy[("shortest", 0)]
    with (out / "compare" / "social.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 3
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stats"]["social"]["reference"] == "risk_dynamics"
    assert {p["score"] for p in summary["predictions"]} == {
        "occlusion",
        "alignability_cost",
        "combined",
    }
    assert len(summary["pareto"]) == 4
    assert (out / "pareto.png").stat().st_size > 0
    assert "intrusion_time_s: shortest > risk_dynamics" in output


def test_bad_numbers_and_a_given_map_are_one_line_exit_2(tmp_path):
    runner = CliRunner()
    bad = runner.invoke(_app(), ["--weights", "heavy"], env={"COLUMNS": "200"})
    assert bad.exit_code == 2 and "weights" in bad.output
    config = tmp_path / "study.yaml"
    config.write_text(yaml.safe_dump({"planner": {"dynamics_map": "mine.npz"}}))
    given = runner.invoke(_app(), ["--config", str(config)], env={"COLUMNS": "200"})
    assert given.exit_code == 2 and "dynamics_map" in given.output
    negative = runner.invoke(_app(), ["--weight", "-1"], env={"COLUMNS": "200"})
    assert negative.exit_code == 2 and "dynamics_weight" in negative.output
