"""The command line: every command runs, bad input gives one clear line and exit 2."""

import os
import subprocess
import sys

import pytest
from PIL import Image
from typer.testing import CliRunner

from testbed.cli.main import app

runner = CliRunner()


def test_world_list_names_shipped_worlds_and_generators():
    result = runner.invoke(app, ["world", "list"])
    assert result.exit_code == 0, result.output
    for word in ("warehouse", "corridor", "aisle_width", "corridor_length"):
        assert word in result.output


@pytest.mark.parametrize("spec", ["warehouse", "corridor:corridors=3,seed=2"])
def test_world_show_writes_a_figure(spec, tmp_path):
    out = tmp_path / "w.png"
    result = runner.invoke(app, ["world", "show", spec, "--out", str(out)])
    assert result.exit_code == 0, result.output
    with Image.open(out) as img:
        assert img.size[0] > 800
    assert "PyBullet vs grid" in result.output


def test_world_show_simulates_a_real_ros_map(shared_data, tmp_path):
    path = shared_data / "maps/patrolling_sim/DIAG_labs/DIAG_labs.yaml"
    result = runner.invoke(app, ["world", "show", str(path), "--out", str(tmp_path / "m.png")])
    assert result.exit_code == 0, result.output
    assert "DIAG_labs" in result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["nowhere"], "unknown world 'nowhere'"),
        (["warehouse:aisles=0"], "warehouse.aisles"),
        (["warehouse:colour=red"], "warehouse.colour"),
        (["warehouse", "--waypoint", "moon"], "unknown waypoint 'moon'"),
        (["warehouse", "--resolution", "-1"], "resolution"),
    ],
)
def test_bad_world_arguments_fail_with_one_clear_line(args, message, tmp_path):
    result = runner.invoke(app, ["world", "show", *args, "--out", str(tmp_path / "x.png")])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output


@pytest.mark.parametrize(
    ("text", "field"),
    [
        (
            "name: w\nbounds: [0, 0, 10, 10]\nobstacles: [{center: [20, 5], size: [1, 1]}]\n",
            "obstacles.0",
        ),
        ("name: w\nbounds: [0, 0, 10, 10]\nwaypoints: {a: [1, .nan, 0]}\n", "waypoints.a"),
        ("name: w\nbounds: [0, 0, 10, 10\n", "malformed YAML"),
        ("image: missing.pgm\nresolution: 0.05\n", "field 'image'"),
        ("image: missing.pgm\nresolution: 0\n", "field 'resolution'"),
    ],
)
def test_bad_world_files_name_the_file_and_field(text, field, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    result = runner.invoke(app, ["world", "show", str(path), "--out", str(tmp_path / "x.png")])
    assert result.exit_code == 2
    assert str(path) in result.output
    assert field in result.output


def test_help_and_worlds_import_stay_light():
    code = (
        "import sys, worlds, testbed.cli.main; "
        "heavy = {'pybullet', 'torch', 'ompl', 'numba', 'matplotlib'} & set(sys.modules); "
        "sys.exit(sorted(heavy) or 0)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    help_run = subprocess.run(
        [sys.executable, "-m", "testbed.cli.main", "--help"], capture_output=True, text=True
    )
    assert help_run.returncode == 0
    assert "world" in help_run.stdout


def test_version_prints_the_package_version():
    from importlib.metadata import version

    result = runner.invoke(app, ["--version"])
    assert (
        result.exit_code == 0
        and result.output.strip() == f"testbed {version('risk-aware-testbed')}"
    )


def test_piped_tables_keep_their_width():
    # Not a terminal: the table is as wide as its rows, not cut at 80 columns.
    out = subprocess.run(
        [sys.executable, "-m", "testbed.cli.main", "world", "list"],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "COLUMNS": ""},
    ).stdout
    widest = max(len(line) for line in out.splitlines())
    assert widest > 80 and "corridor_length" in out
