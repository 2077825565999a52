"""testbed drive: the results folder, a spec file with options on top, JSON, bad input."""

from __future__ import annotations

import json

import pytest
import yaml
from helpers import building_grid, ell_world
from typer.testing import CliRunner

from testbed.cli.main import app
from testbed.experiments.results import RESULT_FILES

# See tests/experiments/test_runner.py: MCL on the 10 m room tracks to a few cm.
APE_RMSE_BOUND_M = 0.15

runner = CliRunner()


def _refuse(token: str) -> None:
    raise ValueError(f"non-standard JSON constant {token}")


@pytest.fixture(scope="module")
def world_file(tmp_path_factory):
    return ell_world().save(tmp_path_factory.mktemp("world") / "ell.yaml")


def test_cli_drive_writes_the_results_folder(world_file, tmp_path):
    out = tmp_path / "drive"
    args = ["drive", "--world", str(world_file), "--seed", "1", "--particles", "300"]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    for name in RESULT_FILES:
        assert (out / name).exists(), name
    assert "APE rmse" in result.output and "reached" in result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ape_rmse_m"] < APE_RMSE_BOUND_M


def test_cli_drive_reads_a_config_file_and_options_override_it(world_file, tmp_path):
    doc = {
        "world": "warehouse",
        "seed": 5,
        "lidar": {"beams": 90, "max_range_m": 12.0},
        "mcl": {"min_particles": 200, "max_particles": 300},
    }
    cfg = tmp_path / "exp.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    cmd = ["drive", "--config", str(cfg), "--world", str(world_file), "--out", str(out)]
    result = runner.invoke(app, cmd)
    assert result.exit_code == 0, result.output
    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["world"] == str(world_file)  # the option wins
    assert resolved["seed"] == 5 and resolved["lidar"]["beams"] == 90  # the file's


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--route", "nope"], "unknown route 'nope'"),
        (["--particles", "0"], "particles"),
        (["--config", "missing.yaml"], "file not found"),
    ],
)
def test_cli_drive_bad_input_exits_2(world_file, tmp_path, args, message):
    cmd = ["drive", "--world", str(world_file), *args, "--out", str(tmp_path / "x")]
    result = runner.invoke(app, cmd)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "Traceback" not in result.output


def test_cli_drive_json_prints_the_summary_alone(world_file, tmp_path):
    out = tmp_path / "run"
    args = ["drive", "--world", str(world_file), "--particles", "300", "--json"]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout, parse_constant=_refuse)  # nothing but the JSON on stdout
    assert doc["summary"]["outcome"] == "reached" and doc["results"] == str(out)
    assert doc["summary"] == json.loads((out / "summary.json").read_text(), parse_constant=_refuse)


def test_a_value_the_run_rejects_names_the_spec_file_it_came_from(world_file, tmp_path):
    spec = tmp_path / "exp.yaml"
    spec.write_text(yaml.safe_dump({"world": str(world_file), "route": "nowhere"}))
    from_file = runner.invoke(app, ["drive", "--config", str(spec), "--out", str(tmp_path)])
    assert from_file.exit_code == 2
    assert f"{spec}: field 'route': unknown route 'nowhere'" in from_file.output
    # The same error from an option is not the file's.
    args = ["drive", "--config", str(spec), "--route", "nope", "--out", str(tmp_path)]
    from_option = runner.invoke(app, args)
    assert from_option.exit_code == 2 and str(spec) not in from_option.output
    assert "field 'route': unknown route 'nope'" in from_option.output


def test_cli_drive_follows_the_automatic_tour_of_a_map_without_routes(tmp_path):
    world = building_grid().save(tmp_path / "building.yaml")
    spec = tmp_path / "spec.yaml"
    spec.write_text(yaml.safe_dump({"places": {"tour_points": 2, "tour_radius_m": 4.0}}))
    out = tmp_path / "drive"
    args = ["drive", "--config", str(spec), "--world", str(world), "--particles", "300"]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "reached" and summary["distance_m"] > 2.0
    assert summary["ape_rmse_m"] < APE_RMSE_BOUND_M


def test_cli_drive_animate_writes_a_gif_of_the_run(world_file, tmp_path, monkeypatch):
    from PIL import Image

    from testbed.figures import animation

    monkeypatch.setattr(animation, "MAX_FRAMES", 8)  # a short GIF: the frames are tested there
    out = tmp_path / "drive"
    args = ["drive", "--world", str(world_file), "--particles", "300", "--animate"]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    steps = len((out / "steps.csv").read_text().splitlines()) - 1
    with Image.open(out / "run.gif") as gif:
        assert gif.n_frames == -(-steps // -(-steps // 8)) <= 8  # every k-th step
