"""Raw CARMEN logs as replay inputs: parsing (FLASER, RLASER, ODOM, ROBOTLASER1; plain, gz,
bz2), the shipped ACES raw log, bad logs, and a replay in a map."""

from __future__ import annotations

import bz2
import gzip
import json
import math

import numpy as np
import pytest
from helpers import square_room_log
from typer.testing import CliRunner

from quality.maps.build import build_grid
from testbed.cli.main import app
from testbed.experiments.spec import ExperimentConfig
from testbed.io.carmen import is_log, read_log, replay_log
from worlds.carmen import read_carmen
from worlds.config import from_mapping
from worlds.errors import InputError
from worlds.se2 import relative

runner = CliRunner()

SNIPPET = """# a hand-written raw log
PARAM robot_frontlaser_offset 0.1 nohost 0
ODOM 0.0 0.0 0.0 0 0 0 10.0 nohost 0
FLASER 4 1.0 2.0 50.0 3.0 0.1 0.0 0.0 0.0 0.0 0.0 10.5 nohost 0.5
ODOM 0.5 0.0 0.1 0 0 0 11.0 nohost 1
FLASER 4 1.5 2.5 49.9 3.5 1.1 0.0 0.2 1.0 0.0 0.2 11.5 nohost 1.5
"""


@pytest.mark.parametrize("suffix", [".log", ".clf.gz", ".log.bz2"])
def test_a_hand_written_raw_log(tmp_path, suffix):
    path = tmp_path / f"tiny{suffix}"
    opener = {".gz": gzip.open, ".bz2": bz2.open}.get(path.suffix, open)
    with opener(path, "wt") as f:
        f.write(SNIPPET)
    assert is_log(path)
    data = read_log(path)
    assert len(data.scans) == 2
    np.testing.assert_allclose([s.stamp_s for s in data.scans], [10.5, 11.5])
    # The no-return code (the largest reading, 50 m, less 1.5 m) becomes inf.
    np.testing.assert_array_equal(data.scans[0].ranges_m, [1.0, 2.0, np.inf, 3.0])
    np.testing.assert_allclose(data.scans[0].angles_rad, np.linspace(-math.pi / 2, math.pi / 2, 4))
    # Odometry: the ODOM lines and every scan's odometry pose, in stamp order.
    np.testing.assert_allclose(data.odom_t_s, [10.0, 10.5, 11.0, 11.5])
    np.testing.assert_allclose(data.odom[3], [1.0, 0.0, 0.2])
    np.testing.assert_allclose(data.mount, [0.1, 0.0, 0.0])
    assert data.duration_s == pytest.approx(1.0)


def test_is_log_knows_carmen_suffixes():
    assert is_log("a/intel-corrected.log.gz") and is_log("x.LOG") and is_log("y.clf.bz2")
    assert not is_log("map.yaml") and not is_log("bag/metadata.yaml") and not is_log("r.bag")


def test_rlaser_and_robotlaser1(tmp_path):
    path = tmp_path / "r.log"
    path.write_text(
        "RLASER 2 1.0 2.0 0 0 0 0.5 0.0 0.0 3.0 h 0\n"
        "ODOM 0.5 0 0 0 0 0 3.5 h 0\n"
        "RLASER 2 1.0 2.0 0 0 0 0.6 0.0 0.0 4.0 h 0\n"
    )
    data = read_log(path)
    np.testing.assert_allclose(data.mount, [0.0, 0.0, math.pi])
    np.testing.assert_allclose(data.odom[:, 0], [0.5, 0.5, 0.6])
    path.write_text(
        # type start fov res max acc mode n r1 r2 r3 m laser(3) robot(3) tv rv 3 safety, t
        "ROBOTLASER1 0 -0.5 1.0 0.5 30 0.01 0 3 1.0 2.0 3.0 0 "
        "1.2 0 0.0 1.0 0.0 0.0 0 0 0 0 0 7.0 h 0\n"
    )
    data = read_log(path)
    np.testing.assert_allclose(data.scans[0].angles_rad, [-0.5, 0.0, 0.5])
    np.testing.assert_allclose(data.odom, [[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(data.mount, [0.2, 0.0, 0.0], atol=1e-12)


def test_the_shipped_aces_raw_log(shared_data):
    data = read_log(shared_data / "laser" / "raw" / "aces.clf.bz2")
    assert len(data.scans) == 7374 and len(data.odom) == 7374 + 7375
    first = data.scans[0]
    assert first.stamp_s == pytest.approx(70.2899) and len(first.ranges_m) == 180
    np.testing.assert_allclose(first.ranges_m[:3], [46.56, 47.31, 12.51])
    np.testing.assert_allclose(data.odom[0], [-0.000602, 0.012727, -1.570796])
    assert np.all(np.diff(data.odom_t_s) >= 0)
    assert data.duration_s == pytest.approx(1435.809999 - 70.2899)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("ODOM 0 0 0 0 0 0 1.0 h 0\n", "odometry but no FLASER"),
        ("RAWLASER1 0 -1 2 1 30 0.01 0 2 1 1 0 1.0 h 0\n", "no laser scans with odometry"),
        ("FLASER 3 1.0 2.0\n", "FLASER needs n, n ranges and two poses"),
    ],
)
def test_bad_logs_are_one_line_errors(tmp_path, text, words):
    path = tmp_path / "bad.log"
    path.write_text(text)
    with pytest.raises(InputError, match=words):
        read_log(path)
    result = runner.invoke(app, ["replay", str(path), "--out", str(tmp_path / "o"), "--map", "m"])
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1


def test_replay_of_a_log_in_its_map_with_relations(tmp_path):
    # A robot circling a square room; its poses as odometry (no ODOM lines), the map built
    # from the same scans at the same poses: the localiser should sit on the poses.
    log = square_room_log(tmp_path / "room.log")
    log.write_text("".join(ln for ln in log.read_text().splitlines(True) if "ODOM" not in ln))
    corrected = read_carmen(log)
    poses = corrected.poses()
    map_yaml = build_grid(corrected.scans).save(tmp_path / "map.yaml")
    t = np.array([s.stamp_s for s in corrected.scans])
    rel = [[t[k], t[k + 3], *relative(poses[k], poses[k + 3]), 0, 0, 0] for k in range(0, 30, 5)]
    rows = [[a, b, x, y, z, r, p, yaw] for a, b, x, y, yaw, z, r, p in rel]
    relations = tmp_path / "room.relations"
    relations.write_text("".join(" ".join(f"{v:.9f}" for v in row) + "\n" for row in rows))
    spec = from_mapping(ExperimentConfig, {"localiser": {"name": "icp_ekf"}})
    out = tmp_path / "replay"
    replay = replay_log(log, spec, out, map_yaml, poses[0], relations=relations)
    assert replay.start_from == "given" and len(replay.t_s) == len(poses)
    err = np.hypot(*(replay.pose_est[:, :2] - poses[:, :2]).T)
    assert err.max() < 0.06  # measured 0.037
    metric = json.loads((out / "relations.json").read_text())
    assert metric["count"] == 6 and metric["trans_m"][0] < 0.05
    assert json.loads((out / "replay.json").read_text())["scans"] == len(poses)
    # On the command line, with the start found by global localisation.
    args = ["replay", str(log), "--map", str(map_yaml), "--out", str(tmp_path / "cli")]
    args += ["--localiser", "icp_ekf"]
    result = runner.invoke(app, [*args, "--relations", str(relations), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["start_from"] == "global"
    late = tmp_path / "late.relations"
    late.write_text("1000 1001 0 0 0 0 0 0\n")
    result = runner.invoke(app, [*args, "--relations", str(late)])
    assert result.exit_code == 2 and "fall outside the log" in result.output
    # A map that does not cover the data: the start lies outside it.
    with pytest.raises(InputError, match=r"the start \(100.00, 5.00\) from the given pose lies"):
        replay_log(log, spec, tmp_path / "far", map_yaml, [100.0, 5.0, 0.0])
