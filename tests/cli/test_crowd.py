"""``testbed crowd-study``: one tiny cell from the command line, and clear errors."""

import typer
import yaml
from helpers import box_world
from typer.testing import CliRunner

from testbed.cli.crowd import register


def _app():
    app = typer.Typer()
    register(app)
    return app


def test_a_tiny_crowd_study_writes_its_table(tmp_path):
    world = box_world().save(tmp_path / "room.yaml")
    spec = {
        "world": str(world),
        "lidar": {"backend": "grid", "beams": 90},
        "control": {"max_time_s": 2.0},
        "actors": {"paths": [[[1.0, 3.3], [9.0, 3.3]]]},
    }
    config = tmp_path / "crowd.yaml"
    config.write_text(yaml.safe_dump(spec))
    args = ["--config", str(config), "--people", "2", "--ranges", "6", "--seeds", "1"]
    args += ["--models", "likelihood_field", "--out", str(tmp_path / "out")]
    result = CliRunner().invoke(_app(), args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    table = (tmp_path / "out" / "table.md").read_text()
    assert "| 6 | 2 | likelihood_field |" in table
    assert (tmp_path / "out" / "runs.csv").read_text().count("\n") == 2


def test_bad_numbers_and_models_are_one_line_exit_2():
    runner = CliRunner()
    bad = runner.invoke(_app(), ["--people", "ten"], env={"COLUMNS": "200"})
    assert bad.exit_code == 2 and "people" in bad.output
    model = runner.invoke(_app(), ["--models", "magic"], env={"COLUMNS": "200"})
    assert model.exit_code == 2 and "unknown model" in model.output
