"""``testbed alignability``: the files, the cache report, ``--json`` and a clear error."""

import json

import numpy as np
import pytest
import typer
from helpers import box_world, combine_lanes, walker_lane
from PIL import Image
from typer.testing import CliRunner

from quality.alignability.layers import LAYERS
from quality.dynamics.files import save_npz
from quality.dynamics.mod import build_map
from testbed.cli.alignability import register

app = typer.Typer()
register(app)


def test_cli_writes_npz_layers_and_figure_and_reports_the_cache(tmp_path):
    world_file = box_world().save(tmp_path / "box.yaml")
    args = ["--world", str(world_file), "--resolution", "0.5",
            "--lidar-range", "6", "--out", str(tmp_path / "out"),
            "--cache-dir", str(tmp_path / "cache")]  # fmt: skip
    runner = CliRunner()
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    assert "miss" in first.output and "alpha_nobili" in first.output
    out = tmp_path / "out"
    with np.load(out / "alignability.npz") as data:
        assert set(LAYERS) <= set(data.files) and {"resolution", "origin", "layers"} <= set(
            data.files
        )
    for name in LAYERS:
        assert (out / "layers" / f"{name}.pgm").is_file()
        assert (out / "layers" / f"{name}.yaml").is_file()
    with Image.open(out / "alignability.png") as img:
        assert img.size[0] > 800
    second = runner.invoke(app, args)
    assert second.exit_code == 0 and "hit" in second.output


def test_cli_bad_world_is_one_clear_line(tmp_path):
    result = CliRunner().invoke(app, ["--world", "nowhere", "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert "unknown world 'nowhere'" in result.output
    assert "Traceback" not in result.output


def _strict(text: str):
    """Parse JSON, refusing NaN and infinity."""

    def refuse(token: str):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_cli_json_prints_one_strict_summary_and_no_tables(tmp_path):
    world_file = box_world().save(tmp_path / "box.yaml")
    args = ["--world", str(world_file), "--resolution", "1.0", "--lidar-range", "6",
            "--out", str(tmp_path / "out"), "--cache-dir", str(tmp_path / "cache"),
            "--json"]  # fmt: skip
    runner = CliRunner()
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    doc = _strict(first.stdout)
    assert doc["world"] == "box_world" and doc["cache_hit"] is False
    assert list(doc["layers"]) == list(LAYERS)
    assert all(set(s) == {"min", "median", "max"} for s in doc["layers"].values())
    assert doc["cells_evaluated"] > 0 and doc["resolution_m"] == 1.0
    assert doc["outputs"]["npz"] == str(tmp_path / "out" / "alignability.npz")
    assert doc["cache_file"].startswith(str(tmp_path / "cache"))
    with np.load(doc["outputs"]["npz"]) as data:
        np.testing.assert_allclose(
            np.median(data["alpha_nobili"][data["evaluated"]]),
            doc["layers"]["alpha_nobili"]["median"],
        )
    second = _strict(runner.invoke(app, args).stdout)
    assert second["cache_hit"] is True and second["layers"] == doc["layers"]


@pytest.mark.parametrize("flag", [[], ["--json"]])
def test_cli_tables_only_without_json(tmp_path, flag):
    world_file = box_world().save(tmp_path / "box.yaml")
    args = ["--world", str(world_file), "--resolution", "1.0", "--out", str(tmp_path / "out"),
            "--cache-dir", str(tmp_path / "cache"), *flag]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert ("cells evaluated" in result.stdout) == (not flag)


def test_cli_unknown_caster_is_one_clear_line(tmp_path):
    world_file = box_world().save(tmp_path / "box.yaml")
    result = CliRunner().invoke(
        app, ["--world", str(world_file), "--caster", "fast", "--out", str(tmp_path / "out")]
    )
    assert result.exit_code == 2
    assert "alignability.caster" in result.output
    assert "Traceback" not in result.output


def test_cli_exports_the_occlusion_of_a_map_of_dynamics(tmp_path):
    world_file = box_world().save(tmp_path / "box.yaml")
    t, ids, xy = combine_lanes(
        walker_lane((0.5, 4.0), 0.0, 1.2, 20, 9.0, 0, np.random.default_rng(0))
    )
    mod_file = save_npz(
        tmp_path / "lane.npz", build_map(t, ids, xy, extent_xy=(0.0, 0.0, 10.0, 8.0))
    )
    args = ["--world", str(world_file), "--resolution", "0.5", "--lidar-range", "6",
            "--out", str(tmp_path / "out"), "--cache-dir", str(tmp_path / "cache"),
            "--dynamics-map", str(mod_file), "--json"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)["occlusion"]
    assert 0.0 < doc["occlusion_mean"] < doc["occlusion_max"] <= 1.0
    for name in ("occlusion", "combined"):
        assert (tmp_path / "out" / "occlusion" / "layers" / f"{name}.yaml").is_file()
    assert list((tmp_path / "cache" / "occlusion").glob("*.npz"))
    far = save_npz(tmp_path / "far.npz", build_map(t, ids, xy + 100.0))
    missed = CliRunner().invoke(app, [*args[:-2], str(far)])
    assert missed.exit_code == 2 and "dynamics_map" in missed.output
