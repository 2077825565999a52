"""``testbed map-quality`` and ``map-quality-bench``: files written, reloads, clear errors."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import typer
from helpers import room_grid, scattered_world, square_room_log
from typer.testing import CliRunner

from quality.maps.defects import DEFECTS
from testbed.cli.map_quality import register
from testbed.studies.map_quality import DETECTOR_METHODS, METHODS
from worlds.grid import OccupancyGrid


@pytest.fixture(scope="module")
def room() -> OccupancyGrid:
    return room_grid()


@pytest.fixture(scope="module")
def cli() -> typer.Typer:
    app = typer.Typer()
    register(app)
    return app


@pytest.fixture(scope="module")
def map_yaml(room, tmp_path_factory):
    return room.save(tmp_path_factory.mktemp("maps") / "room.yaml")


TINY_FLAGS = ["--epochs", "1", "--latent", "4"]


def test_cli_trains_assesses_and_reloads(cli, map_yaml, tmp_path):
    runner = CliRunner()
    out = tmp_path / "first"
    res = runner.invoke(
        cli, ["map-quality", str(map_yaml), "--train", "--out", str(out), *TINY_FLAGS]
    )
    assert res.exit_code == 0, res.output
    for name in ("map_quality.png", "loss.npy", "flags.npy", "flags.png", "model.pt"):
        assert (out / name).is_file(), name
    loss = np.load(out / "loss.npy")
    assert loss.shape == (80, 100)
    again = tmp_path / "again"
    res = runner.invoke(
        cli, ["map-quality", str(map_yaml), "--model", str(out / "model.pt"), "--out", str(again)]
    )
    assert res.exit_code == 0, res.output
    np.testing.assert_array_equal(np.load(again / "loss.npy"), loss)
    np.testing.assert_array_equal(np.load(again / "flags.npy"), np.load(out / "flags.npy"))


def test_cli_errors_are_one_line_and_exit_2(cli, map_yaml, tmp_path):
    runner = CliRunner()
    res = runner.invoke(cli, ["map-quality", str(map_yaml), "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--model" in res.output
    bad = tmp_path / "bad.pt"
    bad.write_text("garbage")
    res = runner.invoke(cli, ["map-quality", str(map_yaml), "--model", str(bad)])
    assert res.exit_code == 2 and "cannot read the model file" in res.output
    model_path = tmp_path / "m28.pt"
    res = runner.invoke(
        cli,
        [
            "map-quality",
            str(map_yaml),
            "--train",
            "--model",
            str(model_path),
            "--out",
            str(tmp_path / "o"),
            *TINY_FLAGS,
        ],
    )
    assert res.exit_code == 0, res.output
    res = runner.invoke(
        cli, ["map-quality", str(map_yaml), "--model", str(model_path), "--patch-size", "32"]
    )
    assert res.exit_code == 2 and "trained on 28 x 28 patches, not 32 x 32" in res.output
    tiny = tmp_path / "tiny.yaml"
    OccupancyGrid(np.zeros((20, 20), np.int8), 0.05).save(tiny)
    res = runner.invoke(cli, ["map-quality", str(tiny), "--model", str(model_path)])
    assert res.exit_code == 2 and "smaller than one 28 x 28 patch" in res.output


def test_cli_bench_writes_scores_and_figures(cli, map_yaml, tmp_path):
    other = OccupancyGrid.from_world(scattered_world(15, (12.0, 9.0), seed=2), 0.1)
    other_yaml = other.save(tmp_path / "other.yaml")
    out = tmp_path / "bench"
    res = CliRunner().invoke(
        cli,
        [
            "map-quality-bench",
            "--train",
            str(map_yaml),
            "--test",
            str(other_yaml),
            "--out",
            str(out),
            *TINY_FLAGS,
        ],
    )
    assert res.exit_code == 0, res.output
    with (out / "scores.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {"map", "defect", "method", "auroc", "average_precision", "iou"} <= set(rows[0])
    # A map, not a log, to train on: no detector.
    assert len(rows) == 2 * len(DEFECTS) * (len(METHODS) - len(DETECTOR_METHODS))
    assert {r["map"] for r in rows} == {"room", "other"}
    for name in ("room_defects.png", "other_defects.png", "auroc.png", "global_metrics.csv"):
        assert (out / name).is_file(), name


@pytest.mark.slow
def test_cli_bench_trains_the_detector_on_a_log_and_map_quality_uses_it(cli, tmp_path):
    # Walls 7.2-7.25 m apart put a corner of the room into a tile of the injected defects.
    train = square_room_log(tmp_path / "train.log", scans=40, side_m=7.25, beams=361)
    test = square_room_log(tmp_path / "test.log", scans=40, side_m=7.2, beams=361)
    other = square_room_log(tmp_path / "other.log", scans=40, side_m=7.3, beams=361)
    out = tmp_path / "bench"
    res = CliRunner().invoke(
        cli,
        [
            "map-quality-bench",
            "--train",
            str(train),
            "--test",
            str(test),
            "--out",
            str(out),
            "--detector-seeds",
            "1",
            "--detector-steps",
            "2",
            "--detector-log",
            str(train),
            "--detector-log",
            str(other),
            *TINY_FLAGS,
        ],
    )
    assert res.exit_code == 0, res.output
    with (out / "scores.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    mapping = [r for r in rows if r["defect"] in ("registration", "loop_closure")]
    assert {r["method"] for r in mapping} == set(METHODS)
    assert (out / "detector.pt").is_file()
    assessed = tmp_path / "assessed"
    built = tmp_path / "built"
    assert CliRunner().invoke(cli, ["map-build", str(test), "--out", str(built)]).exit_code == 0
    res = CliRunner().invoke(
        cli,
        [
            "map-quality",
            str(built / "test.yaml"),
            "--detector",
            str(out / "detector.pt"),
            "--out",
            str(assessed),
        ],
    )
    assert res.exit_code == 0, res.output
    for name in ("map_quality.png", "loss.npy", "flags.png", "regions.csv", "regions.json"):
        assert (assessed / name).is_file(), name
    res = CliRunner().invoke(
        cli, ["map-quality", str(built / "test.yaml"), "--detector", str(tmp_path / "no.pt")]
    )
    assert res.exit_code == 2 and "no such detector file" in res.output


def test_cli_map_build_writes_maps_and_refuses_bad_logs_in_one_line(cli, tmp_path):
    log = square_room_log(tmp_path / "room.log")
    runner = CliRunner()
    out = tmp_path / "built"
    res = runner.invoke(
        cli, ["map-build", str(log), "--out", str(out), "--defect", "registration", "--seed", "3"]
    )
    assert res.exit_code == 0, res.output
    assert (out / "room.yaml").is_file() and (out / "room-registration-mask.png").is_file()
    empty = tmp_path / "empty.log"
    empty.write_text("")
    for args, message in [
        ([str(empty)], "no FLASER lines"),
        ([str(log), "--defect", "melt"], "unknown defect 'melt'"),
        ([str(tmp_path / "missing.log")], "file not found"),
    ]:
        res = runner.invoke(cli, ["map-build", *args, "--out", str(tmp_path / "bad")])
        assert res.exit_code == 2, res.output
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and message in lines[0]
    assert not (tmp_path / "bad").exists()
