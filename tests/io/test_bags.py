"""ROS 2 bags: a recorded run reads back with rosbags (types, frames, stamps), and replaying
it with the same localiser and seed repeats the live run; bags without the topics are refused."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from helpers import ell_world
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

from testbed.cli.main import app
from testbed.experiments.results import RESULT_FILES
from testbed.experiments.spec import ExperimentConfig, load_spec
from testbed.io.bag_messages import Messages, scan_from_msg, typestore
from testbed.io.bags import BagTopics, record_run, replay_bag
from testbed.localisation.config import MCLConfig
from worlds import LidarSpec
from worlds.config import from_mapping
from worlds.errors import InputError
from worlds.lidar import Scan

runner = CliRunner()

EXPECTED_TYPES = {
    "/scan": "sensor_msgs/msg/LaserScan",
    "/odom": "nav_msgs/msg/Odometry",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/ground_truth": "geometry_msgs/msg/PoseStamped",
    "/initialpose": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/estimate": "geometry_msgs/msg/PoseWithCovarianceStamped",
}


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    world = ell_world().save(tmp_path_factory.mktemp("world") / "ell.yaml")
    return ExperimentConfig(
        world=str(world),
        seed=3,
        lidar=LidarSpec(beams=90, max_range_m=12.0),
        mcl=MCLConfig(min_particles=200, max_particles=300),
    )


@pytest.fixture(scope="module")
def recording(config, tmp_path_factory):
    return record_run(config, tmp_path_factory.mktemp("rec") / "run")


def _messages(bag):
    with AnyReader([bag], default_typestore=typestore()) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        msgs = {topic: [] for topic in types}
        for conn, t_ns, raw in reader.messages():
            msgs[conn.topic].append((t_ns, reader.deserialize(raw, conn.msgtype)))
    return types, msgs


def test_the_bag_reads_back_with_types_frames_and_stamps(recording):
    folder = recording.folder
    for name in (*RESULT_FILES, "map.yaml", "map.pgm"):
        assert (folder / name).exists(), name
    types, msgs = _messages(recording.bag)
    assert types == EXPECTED_TYPES
    result = recording.result
    steps = len(result.t_s)
    stamps = np.round(result.t_s * 1e9).astype(np.int64)
    for topic in ("/scan", "/odom", "/tf", "/ground_truth", "/estimate"):
        assert len(msgs[topic]) == steps, topic
        t_ns = np.array([t for t, _ in msgs[topic]])
        header_ns = np.array(
            [
                (m.transforms[0] if topic == "/tf" else m).header.stamp.sec * 10**9
                + (m.transforms[0] if topic == "/tf" else m).header.stamp.nanosec
                for _, m in msgs[topic]
            ]
        )
        np.testing.assert_array_equal(t_ns, stamps)
        np.testing.assert_array_equal(header_ns, stamps)
    assert recording.messages == 5 * steps + 1
    scan = msgs["/scan"][3][1]
    assert scan.header.frame_id == "base_link" and len(scan.ranges) == 90
    assert scan.range_max == pytest.approx(12.0)
    odom = msgs["/odom"][3][1]
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    tf = msgs["/tf"][3][1].transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("odom", "base_link")
    assert tf.transform.translation.x == odom.pose.pose.position.x
    truth = msgs["/ground_truth"][3][1]
    assert truth.header.frame_id == "map"
    assert truth.pose.position.x == pytest.approx(result.pose_true[3, 0], abs=1e-12)
    qz, qw = truth.pose.orientation.z, truth.pose.orientation.w
    assert 2.0 * np.arctan2(qz, qw) == pytest.approx(result.pose_true[3, 2], abs=1e-9)
    ((t0, initial),) = msgs["/initialpose"]
    assert t0 == 0 and initial.header.frame_id == "map"
    cov = np.asarray(initial.pose.covariance).reshape(6, 6)
    assert cov[0, 0] == pytest.approx(0.01) and cov[5, 5] == pytest.approx(0.0025)


def test_replay_with_the_same_localiser_and_seed_repeats_the_live_run(recording, config, tmp_path):
    replay = replay_bag(recording.bag, config, tmp_path / "replay")
    live, again = recording.result, replay.result
    # The filter took the same path: the same particle counts and covariances, bit for bit.
    # One code path on the same inputs (the live localiser saw them as the bag stores
    # them, AsStored), the same seed, one machine: a rerun, so exact.
    np.testing.assert_array_equal(again.n_particles, live.n_particles)
    np.testing.assert_array_equal(again.cov, live.cov)
    # The estimate carried forward by odometry between updates reads the odometry through
    # the bag's quaternions: the same to rounding.
    np.testing.assert_allclose(again.pose_est, live.pose_est, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(again.error_m, live.error_m, rtol=0.0, atol=1e-12)
    for name in RESULT_FILES:
        assert (tmp_path / "replay" / name).exists(), name


def test_mcap_storage_and_another_localiser_on_the_bag(config, tmp_path):
    rec = record_run(config, tmp_path / "mcap", BagTopics(storage="mcap"))
    assert any(p.suffix == ".mcap" for p in rec.bag.iterdir())
    ekf = from_mapping(ExperimentConfig, {"localiser": {"name": "icp_ekf"}}, config)
    replay = replay_bag(rec.bag, ekf, tmp_path / "ekf")
    assert np.all(replay.result.n_particles == 0)
    assert replay.result.summary().ape_rmse_m < 0.1


def test_replay_without_ground_truth_writes_the_estimate(recording, config, tmp_path):
    topics = BagTopics(ground_truth="/no_truth")
    replay = replay_bag(recording.bag, config, tmp_path / "r", topics=topics)
    assert replay.result is None and len(replay.t_s) == len(recording.result.t_s)
    assert (tmp_path / "r" / "estimate.tum").exists()


@pytest.mark.parametrize(
    ("topics", "words"),
    [
        ({"scan": "/laser"}, "the bag has no scan topic '/laser'"),
        ({"odom": "/ground_truth"}, "is geometry_msgs/msg/PoseStamped, not nav_msgs/msg/Odometry"),
    ],
)
def test_a_bag_without_the_topics_is_refused(recording, config, tmp_path, topics, words):
    with pytest.raises(InputError, match="bag") as info:
        replay_bag(recording.bag, config, tmp_path / "r", topics=BagTopics(**topics))
    assert words in str(info.value)
    assert not (tmp_path / "r").exists()  # nothing half-written


def test_cli_record_then_replay(config, tmp_path):
    spec = tmp_path / "spec.yaml"
    spec.write_text(
        f"world: {config.world}\nseed: 3\nlidar: {{beams: 90, max_range_m: 12.0}}\n"
        "mcl: {min_particles: 200, max_particles: 300}\n"
    )
    rec = runner.invoke(app, ["record", "--config", str(spec), "--out", str(tmp_path / "run")])
    assert rec.exit_code == 0, rec.output
    bag = tmp_path / "run" / "bag"
    args = ["replay", str(bag), "--out", str(tmp_path / "replay"), "--config", str(spec)]
    result = runner.invoke(app, [*args, "--localiser", "helpers:DeadReckoning"])
    assert result.exit_code == 0, result.output
    assert "APE rmse" in result.output


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--scan-topic", "/laser"], "no scan topic '/laser'"),
        (["--localiser", "nope"], "unknown localiser 'nope'"),
        (["--initial-pose", "1,2"], "is not x,y,yaw"),
    ],
)
def test_cli_replay_bad_input_is_one_line_and_exit_2(recording, tmp_path, extra, words):
    args = ["replay", str(recording.bag), "--out", str(tmp_path / "r"), *extra]
    result = runner.invoke(app, args)
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and words in lines[0], result.output


def test_coral_evaluation_reads_a_bags_scans_at_their_ground_truth(recording):
    from testbed.studies.coral import SimScans, load_scan_set

    scans = load_scan_set(str(recording.bag), SimScans(), np.random.default_rng(0))
    assert scans.name == "run" and len(scans.scans) == len(recording.result.t_s)
    np.testing.assert_allclose(scans.poses(), recording.result.pose_true, atol=1e-9)
    assert len(scans.scans[5].ranges_m) == 90


MOUNT = (0.2, 0.0, np.pi / 2)  # 0.2 m forward, turned 90 degrees left


@pytest.fixture(scope="module")
def mounted(config, tmp_path_factory):
    spec = from_mapping(ExperimentConfig, {"lidar": {"mount": list(MOUNT)}}, config)
    return spec, record_run(spec, tmp_path_factory.mktemp("mounted") / "run")


def test_a_mounted_lidar_is_written_on_tf_static_and_scans_in_its_frame(mounted):
    _spec, rec = mounted
    types, msgs = _messages(rec.bag)
    assert types["/tf_static"] == "tf2_msgs/msg/TFMessage" and len(msgs["/tf_static"]) == 1
    (edge,) = msgs["/tf_static"][0][1].transforms
    assert (edge.header.frame_id, edge.child_frame_id) == ("base_link", "laser")
    assert edge.transform.translation.x == pytest.approx(0.2, abs=1e-12)
    assert {m.header.frame_id for _, m in msgs["/scan"]} == {"laser"}
    # The live run tracked: its localiser read the scans through the mount.
    assert rec.result.summary().ape_rmse_m < 0.1


def test_a_mounted_recording_replays_to_the_live_estimate_with_no_flags(mounted, tmp_path):
    _spec, rec = mounted
    result = runner.invoke(app, ["replay", str(rec.bag), "--out", str(tmp_path / "r"), "--json"])
    assert result.exit_code == 0, result.output
    replayed = load_spec(ExperimentConfig, tmp_path / "r" / "config.yaml")
    assert replayed.seed == 3 and replayed.lidar.mount == rec_mount(rec)
    summary = json.loads(result.output)["summary"]
    # The recording's config.yaml (seed 3, MCL) and the mount from /tf_static: one code path
    # on the inputs the live run saw; the carried estimate to rounding (quaternions).
    live = rec.result.summary()
    assert summary["ape_rmse_m"] == pytest.approx(live.ape_rmse_m, rel=0, abs=1e-12)
    again = replay_bag(rec.bag, replayed, tmp_path / "lib")
    np.testing.assert_array_equal(again.result.cov, rec.result.cov)
    np.testing.assert_allclose(again.pose_est, rec.result.pose_est, rtol=0.0, atol=1e-12)


def rec_mount(rec):
    return load_spec(ExperimentConfig, rec.folder / "config.yaml").lidar.mount


def test_a_scan_frame_without_a_transform_to_the_base_is_refused(mounted, config, tmp_path):
    _spec, rec = mounted
    no_tf = BagTopics(tf_static="/none", tf="/none")
    with pytest.raises(InputError, match="'laser' has no transform to the base frame"):
        replay_bag(rec.bag, config, tmp_path / "r", topics=no_tf)
    # On the command line, with a spec that gives no mount (the recording's own gives it,
    # which replay would then fall back to).
    spec = tmp_path / "spec.yaml"
    spec.write_text("seed: 3\n")
    args = ["replay", str(rec.bag), "--out", str(tmp_path / "c"), "--config", str(spec)]
    result = runner.invoke(app, [*args, "--base-frame", "base_footprint"])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "no transform to the base frame 'base_footprint'" in lines[0]
    # A mount given by hand replaces the missing transform.
    ok = replay_bag(rec.bag, config, tmp_path / "m", topics=no_tf, mount=rec_mount(rec))
    assert ok.result.summary().ape_rmse_m < 0.1


def test_rep_117_readings(tmp_path):
    msgs = Messages()
    scan = Scan(np.ones(6), np.linspace(-1.0, 1.0, 6))
    msg = msgs.scan(scan, 0, 10.0, 0.1)
    msg.range_min = 0.1
    msg.ranges = np.array([0.0, 0.05, np.nan, np.inf, -np.inf, 10.0], dtype=np.float32)
    got = scan_from_msg(msg)
    # 0 and below range_min: too close or a driver's no-return, never a hit; NaN stays a
    # dropped beam; +inf, -inf and range_max: no return.
    assert (
        np.isinf(got.ranges_m[[0, 1, 3, 4, 5]]).all() and (got.ranges_m[[0, 1, 3, 4, 5]] > 0).all()
    )
    assert np.isnan(got.ranges_m[2])
    assert len(got.points()) == 0
    msg.ranges = np.array([0.5, 9.99, 1.0, 2.0, 3.0, 4.0], dtype=np.float32)
    np.testing.assert_allclose(scan_from_msg(msg).ranges_m, msg.ranges, rtol=1e-7)
    # Any angle range and increment: beam i at angle_min + i * angle_increment.
    msg.angle_min, msg.angle_increment = 2.0, -0.25
    np.testing.assert_allclose(scan_from_msg(msg).angles_rad, 2.0 - 0.25 * np.arange(6), atol=1e-6)


def test_without_a_reference_the_scan_to_map_agreement_tells_a_lost_map(mounted, tmp_path):
    spec, rec = mounted
    no_truth = BagTopics(ground_truth="/none")
    good = replay_bag(rec.bag, spec, tmp_path / "good", topics=no_truth)
    summary = json.loads((tmp_path / "good" / "summary.json").read_text())
    assert summary["ape_rmse_m"] is None and summary["outcome"] == "tracked"
    assert summary["agreement_mean"] > 0.8 and (tmp_path / "good" / "run.png").exists()
    assert good.agreement.outcome == "tracked"
    # The mount ignored (the lidar read as facing forward, as replay once did): the scans
    # stop fitting the map, and the run says so.
    args = ["replay", str(rec.bag), "--out", str(tmp_path / "bad"), "--mount", "0,0,0"]
    result = runner.invoke(app, [*args, "--truth-topic", "/none"])
    assert result.exit_code == 0, result.output
    assert "lost the map" in result.output
    lost = json.loads((tmp_path / "bad" / "summary.json").read_text())
    assert lost["outcome"] == "lost_map" and lost["agreement_mean"] < 0.5
    # The introspection monitor, every period_steps scans, sees it too.
    rows = list(csv.DictReader((tmp_path / "good" / "agreement.csv").open()))
    checked = [r for r in rows if r["monitor_risk"] != "nan"]
    period = spec.monitor.period_steps
    assert len(checked) == summary["monitor_checks"] == -(-len(rows) // period)
    assert all(0.0 < float(r["alpha_nobili"]) <= 1.0 for r in checked)
    assert lost["monitor_risk_mean"] > summary["monitor_risk_mean"]
    assert lost["monitor_flagged_share"] > summary["monitor_flagged_share"]


def test_a_ros1_copy_of_a_bag_replays_to_the_same_estimate(mounted, tmp_path):
    from rosbags.convert import convert

    spec, rec = mounted
    ros1 = tmp_path / "run.bag"
    convert([rec.bag], ros1, "sqlite3", 8, None, "file", typestore(), None, [], [], [], [])
    with AnyReader([ros1]) as reader:
        assert reader.is2 is False  # a ROS 1 bag, with its own message definitions
    a = replay_bag(rec.bag, spec, tmp_path / "ros2")
    b = replay_bag(ros1, spec, tmp_path / "ros1", map_yaml=rec.map_yaml)
    # The same messages (the mount on /tf_static too): the same estimate, bit for bit.
    np.testing.assert_array_equal(b.pose_est, a.pose_est)
    np.testing.assert_array_equal(b.cov, a.cov)
    assert b.agreement.outcome == "tracked"


def test_without_an_odometry_topic_the_odometry_comes_from_tf(recording, config, tmp_path):
    a = replay_bag(recording.bag, config, tmp_path / "odom")
    b = replay_bag(recording.bag, config, tmp_path / "tf", topics=BagTopics(odom="/none"))
    # odom -> base_link on /tf holds the same poses as /odom: the same estimate.
    np.testing.assert_array_equal(b.pose_est, a.pose_est)
    np.testing.assert_array_equal(b.cov, a.cov)
    with pytest.raises(InputError, match="no odometry: no messages on '/none' and no odom2"):
        replay_bag(
            recording.bag,
            config,
            tmp_path / "x",
            topics=BagTopics(odom="/none", odom_frame="odom2"),
        )
    with pytest.raises(InputError, match="no odom topic '/none'"):
        replay_bag(recording.bag, config, tmp_path / "y", topics=BagTopics(odom="/none", tf="/no"))
