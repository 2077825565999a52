"""The alignability study on replayed data: the error series from relations (short ones,
placed at their second stamp, shared stamps averaged), the data's lidar, and the command
on a log with relations."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from helpers import room_grid, square_room_log
from typer.testing import CliRunner

from quality.maps.build import build_grid
from testbed.cli.main import app
from testbed.io.replay import Replay
from testbed.studies.alignability import METRICS
from testbed.studies.alignability_data import MAX_RELATION_S, data_lidar, error_series
from worlds import LidarSpec
from worlds.carmen import read_carmen
from worlds.errors import InputError
from worlds.se2 import relative

runner = CliRunner()


def _straight_replay(grid):
    """A replay whose estimate drives along x at 1 m/s for 20 s, one scan a second."""
    t = np.arange(21.0)
    est = np.column_stack([t, np.zeros_like(t), np.zeros_like(t)])
    lidar = LidarSpec(beams=4)
    return Replay(
        None, t, est, np.zeros((21, 3, 3)), None, est[0], "given", 1.0, 20.0, lidar, grid, t[:4]
    )


def test_relations_give_short_stretches_errors_at_their_second_stamp(tmp_path):
    replay = _straight_replay(room_grid())
    rows = [
        (0.0, 1.0, 1.0),  # the estimate moved 1 m: no error
        (2.0, 3.0, 0.9),  # 0.1 m
        (2.5, 3.0, 0.3),  # 0.2 m, the same second stamp: averaged with the one above
        (5.0, 5.0 + MAX_RELATION_S + 1.0, 0.0),  # too long: left out
        (7.0, 9.0, 2.5),  # 0.5 m
    ]
    path = tmp_path / "r.relations"
    path.write_text("".join(f"{a} {b} {x} 0 0 0 0 0\n" for a, b, x in rows))
    reference, t_s, error, index = error_series(replay, path)
    assert reference == "relations"
    np.testing.assert_allclose(t_s, [1.0, 3.0, 9.0])
    np.testing.assert_allclose(error, [0.0, 0.15, 0.5], atol=1e-12)
    np.testing.assert_array_equal(index, [1, 3, 9])
    with pytest.raises(InputError, match="no reference"):
        error_series(replay, None)


def test_the_data_lidar_has_the_scans_beams_and_field_of_view():
    carmen = np.linspace(-math.pi / 2, math.pi / 2, 180)
    lidar = data_lidar(carmen, LidarSpec(max_range_m=20.0, mount=(0.1, 0.0, 0.0)))
    np.testing.assert_allclose(lidar.angles(), carmen, atol=1e-12)
    assert lidar.max_range_m == 20.0 and lidar.mount == (0.1, 0.0, 0.0)
    circle = -math.pi + 2 * math.pi * np.arange(360) / 360
    np.testing.assert_allclose(data_lidar(circle, LidarSpec()).angles(), circle, atol=1e-12)


def test_the_command_studies_a_log_with_relations(tmp_path):
    log = square_room_log(tmp_path / "room.log", scans=120)
    log.write_text("".join(ln for ln in log.read_text().splitlines(True) if "ODOM" not in ln))
    corrected = read_carmen(log)
    poses = corrected.poses()
    map_yaml = build_grid(corrected.scans).save(tmp_path / "map.yaml")
    t = np.array([s.stamp_s for s in corrected.scans])
    with (tmp_path / "room.relations").open("w") as f:
        for k in range(0, 110, 2):
            x, y, yaw = relative(poses[k], poses[k + 2])
            f.write(f"{t[k]:.9f} {t[k + 2]:.9f} {x:.9f} {y:.9f} 0 0 0 {yaw:.9f}\n")
    out = tmp_path / "study"
    start = ",".join(f"{v:.9f}" for v in poses[0])
    args = ["alignability-vs-error", "--data", str(log), "--map", str(map_yaml)]
    spec = tmp_path / "spec.yaml"
    spec.write_text("localiser: {name: icp_ekf}\n")
    args += ["--initial-pose", start, "--config", str(spec)]
    result = runner.invoke(
        app, [*args, "--relations", str(tmp_path / "room.relations"), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert "error from the relations: 55 points" in result.output
    series = list(csv.DictReader((out / "timeseries.csv").open()))
    assert len(series) == 55 and set(METRICS) <= set(series[0])
    # Localised in the map of the same scans, the relation errors are small.
    assert max(float(r["error_m"]) for r in series) < 0.1
    granger = list(csv.DictReader((out / "granger.csv").open()))
    assert [r["metric"] for r in granger] == list(METRICS)
    assert (out / "replay" / "estimate.tum").exists()
