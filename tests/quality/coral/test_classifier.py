"""Self-supervised alignment classifier (train, predict, save/load) and the online CorAl
monitor, on scans ray cast in small synthetic worlds."""

import dataclasses
import json

import numpy as np
import pytest
from helpers import box_world, free_poses, scattered_world

from quality.coral.classifier import (
    Perturbations,
    fit_classifier,
    load_classifier,
    pair_features,
    training_set,
)
from quality.coral.entropy import Coral
from quality.coral.scorers import PointToLine
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.coral_monitor import FIRST_CHECK, CoralMonitor
from testbed.localisation.mcl import MCLConfig
from worlds import LidarSpec, OccupancyGrid, Scan
from worlds.errors import InputError
from worlds.raycast import raycast
from worlds.se2 import compose, inverse, relative

SPEC = LidarSpec(beams=360, max_range_m=12.0, range_noise_std_m=0.01)
# Consecutive scans: 0.2 m ahead and a little turn.
STEP = np.array([0.2, 0.0, 0.05])


def scans_at(world, poses, rng):
    grid = OccupancyGrid.from_world(world, 0.02)
    ranges = SPEC.corrupt(raycast(grid, poses, SPEC), rng)
    return [Scan(r, SPEC.angles(), pose_world=p) for r, p in zip(ranges, poses, strict=True)]


def scan_pairs(world, n, seed):
    """``n`` (reference, source) pairs of scans ``STEP`` apart at free poses."""
    rng = np.random.default_rng(seed)
    start = free_poses(world, n, 0.6, rng)
    scans = scans_at(world, np.concatenate([start, compose(start, STEP)]), rng)
    return list(zip(scans[:n], scans[n:], strict=True))


@pytest.fixture(scope="module")
def trained():
    """A CorAl classifier trained on the box room, and held-out pairs of another world."""
    perturbations = Perturbations(per_pair=6)
    x, y = training_set(
        scan_pairs(box_world(), 25, seed=0),
        Coral(radius_m=0.3),
        perturbations,
        np.random.default_rng(1),
    )
    return fit_classifier(Coral(radius_m=0.3), x, y), scan_pairs(
        scattered_world(seed=2), 20, seed=3
    )


def test_perturbation_offsets_follow_the_grid():
    p = Perturbations(
        magnitudes_m=(0.1, 0.3),
        directions=4,
        yaws_rad=(0.0, 0.02),
        per_pair=16,
        magnitude_weights=None,
    )
    off = p.offsets(np.random.default_rng(0))
    assert off.shape == (16, 3)
    # The whole grid: every magnitude with every direction and yaw size, once.
    mags = np.round(np.hypot(off[:, 0], off[:, 1]), 9)
    assert sorted(mags) == [0.1] * 8 + [0.3] * 8
    assert sorted(np.round(np.abs(off[:, 2]), 9)) == [0.0] * 8 + [0.02] * 8
    heading = np.arctan2(off[:, 1], off[:, 0])
    for m in (0.1, 0.3):
        h = np.sort(
            np.mod(heading[(mags == m) & (off[:, 2] == 0.0)] - heading[mags == m][0], 2 * np.pi)
        )
        np.testing.assert_allclose(np.diff(h), np.pi / 2, atol=1e-9)
    np.testing.assert_array_equal(off, p.offsets(np.random.default_rng(0)))


def test_bad_perturbations_raise():
    with pytest.raises(InputError):
        Perturbations(per_pair=0)
    with pytest.raises(InputError):
        Perturbations(magnitudes_m=(0.0,))
    with pytest.raises(InputError):
        Perturbations(magnitudes_m=(0.1, 0.3))  # the default weights are for 5 magnitudes
    with pytest.raises(InputError):
        Perturbations(magnitudes_m=(0.1, 0.3), magnitude_weights=(1.0, 0.0))


def test_magnitude_weights_draw_the_heavier_magnitudes_more_often():
    p = Perturbations(
        magnitudes_m=(0.05, 0.5),
        directions=4,
        yaws_rad=(0.0,),
        per_pair=2,
        magnitude_weights=(4.0, 1.0),
    )
    rng = np.random.default_rng(0)
    mags = np.round(np.hypot(*np.concatenate([p.offsets(rng) for _ in range(500)])[:, :2].T), 9)
    small = np.count_nonzero(mags == 0.05)
    assert small + np.count_nonzero(mags == 0.5) == len(mags)
    # Equal weights would give half; 4:1 weights give well over two thirds.
    assert small > 0.65 * len(mags)
    equal = Perturbations(
        magnitudes_m=(0.05, 0.5), directions=4, yaws_rad=(0.0,), per_pair=2, magnitude_weights=None
    )
    mags = np.round(np.hypot(*np.concatenate([equal.offsets(rng) for _ in range(500)])[:, :2].T), 9)
    assert 0.4 < np.count_nonzero(mags == 0.05) / len(mags) < 0.6


def test_training_set_labels_one_aligned_per_pair():
    pairs = scan_pairs(box_world(), 4, seed=5)
    x, y = training_set(
        pairs, Coral(radius_m=0.3), Perturbations(per_pair=3), np.random.default_rng(0)
    )
    assert x.shape == (16, len(Coral.feature_names)) and np.all(np.isfinite(x))
    np.testing.assert_array_equal(y, np.tile([1, 0, 0, 0], 4))
    # Misaligned pairs have the larger joint - separate entropy (mean at both radii and
    # the median per point).
    names = Coral.feature_names
    for joint, sep in (("joint", "separate"), ("joint_wide", "separate_wide")):
        diff = (x[:, names.index(joint)] - x[:, names.index(sep)]).reshape(4, 4)
        assert np.all(diff[:, :1] < diff[:, 1:])
    median = x[:, names.index("median_diff")].reshape(4, 4)
    assert np.all(median[:, :1] < median[:, 1:])


def test_classifier_generalises_to_another_world(trained):
    clf, test_pairs = trained
    aligned = [clf.p_aligned(a, a.pose_world, b, b.pose_world) for a, b in test_pairs]
    moved = [
        clf.p_aligned(
            a, a.pose_world, b, compose(b.pose_world, [0.3 * np.cos(t), 0.3 * np.sin(t), 0.0])
        )
        for t, (a, b) in zip(np.linspace(0, 2 * np.pi, len(test_pairs)), test_pairs, strict=True)
    ]
    accuracy = 0.5 * (np.mean(np.array(aligned) >= 0.5) + np.mean(np.array(moved) < 0.5))
    assert accuracy >= 0.9
    assert np.median(aligned) > np.median(moved)


def test_save_load_round_trip(tmp_path, trained):
    clf, pairs = trained
    path = clf.save(tmp_path / "clf.json")
    assert path.stat().st_size < 2000
    again = load_classifier(path)
    a, b = pairs[0]
    poses = compose(b.pose_world, np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.4, 0.02]]))
    f = pair_features(clf.scorer, a, a.pose_world, b, poses)
    np.testing.assert_array_equal(again.p_aligned_features(f), clf.p_aligned_features(f))
    assert again.scorer == clf.scorer


def test_unscorable_features_mean_not_aligned(trained):
    clf, _ = trained
    np.testing.assert_array_equal(
        clf.p_aligned_features(np.full((2, len(Coral.feature_names)), np.nan)), [0.0, 0.0]
    )


def test_fit_needs_both_classes():
    with pytest.raises(InputError, match="aligned and misaligned"):
        fit_classifier(PointToLine(), np.ones((5, 2)), np.ones(5))


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("not json", "malformed JSON"),
        ('{"format": 99}', "format"),
        ('{"format": 1, "scorer": "nope"}', "unknown scorer"),
        ('{"format": 1, "scorer": "coral", "scorer_params": {}}', "missing or malformed"),
    ],
)
def test_load_rejects_bad_files(tmp_path, text, words):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(InputError, match=words):
        load_classifier(path)
    with pytest.raises(InputError, match="not found"):
        load_classifier(tmp_path / "missing.json")


def test_load_rejects_wrong_feature_count(tmp_path, trained):
    clf, _ = trained
    doc = clf.to_dict()
    doc["weights"] = [1.0, 2.0]
    path = tmp_path / "short.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="weights"):
        load_classifier(path)


def test_monitor_flags_a_jump_in_the_estimate(trained):
    clf, pairs = trained
    monitor = CoralMonitor(clf)
    a, b = pairs[0]
    assert monitor.update(a, a.pose_world) is FIRST_CHECK
    good = monitor.update(b, b.pose_world)
    assert good.p_aligned >= 0.5 and not good.flagged and 0.0 < good.overlap <= 1.0
    monitor.reset()
    monitor.update(a, a.pose_world)
    jump = monitor.update(b, compose(b.pose_world, [0.0, 0.4, 0.0]))
    assert jump.flagged and jump.p_aligned < good.p_aligned
    assert jump.joint - jump.separate > good.joint - good.separate


def test_monitor_with_a_lag_compares_with_the_scan_that_far_back(trained):
    clf, pairs = trained
    a, b = pairs[0]
    monitor = CoralMonitor(clf, lag=2)
    assert monitor.update(a, a.pose_world) is FIRST_CHECK
    # Early in a run the oldest scan is the reference: a, then b against a.
    first = monitor.update(b, b.pose_world)
    assert not first.flagged
    # Two steps on, b is compared with a again, now at a wrong estimate of a's pose:
    # unlike a one-step monitor, which compares b with b.
    far = CoralMonitor(clf, lag=2)
    near = CoralMonitor(clf)
    for m in (far, near):
        m.update(a, compose(a.pose_world, [0.0, 0.4, 0.0]))
        m.update(b, b.pose_world)
    assert far.update(b, b.pose_world).flagged
    assert not near.update(b, b.pose_world).flagged


def test_monitor_needs_a_coral_classifier(trained):
    clf, _ = trained
    x = np.array([[0.01, 0.9], [0.2, 0.5], [0.02, 0.95], [0.3, 0.4]])
    baseline = fit_classifier(PointToLine(), x, [1, 0, 1, 0])
    with pytest.raises(InputError, match="CorAl"):
        CoralMonitor(baseline)
    with pytest.raises(InputError, match="threshold"):
        CoralMonitor(clf, threshold=1.5)
    with pytest.raises(InputError, match="lag"):
        CoralMonitor(clf, lag=0)


def test_monitor_in_the_closed_loop_scores_every_step(trained, tmp_path):
    clf, _ = trained
    path = clf.save(tmp_path / "coral.json")
    world = box_world().save(tmp_path / "room.yaml")
    config = ExperimentConfig(
        world=str(world),
        lidar=SPEC,
        mcl=MCLConfig(min_particles=200, max_particles=300),
        coral_classifier=str(path),
    )
    result = run_experiment(config)
    p = result.coral_p_aligned
    assert np.isnan(p[0]) and np.all(np.isfinite(p[1:]))
    # A well-localised run: consecutive scans at the estimates agree almost everywhere.
    assert result.outcome == "reached" and result.summary().ape_rmse_m < 0.15
    summary = result.summary()
    assert summary.coral_flagged_steps <= 0.1 * len(p)
    # The few flags mark the steps where the estimate jumped: its motion between the two
    # scans differs from the true motion far more than on the other steps.
    flagged = p[1:] < 0.5
    d_est = relative(result.pose_est[:-1], result.pose_est[1:])
    d_true = relative(result.pose_true[:-1], result.pose_true[1:])
    jump = np.hypot(*(d_est - d_true)[:, :2].T)
    assert flagged.any() and np.median(jump[flagged]) > 3.0 * np.median(jump[~flagged])
    assert summary.coral_p_aligned_min == pytest.approx(np.nanmin(p))
    # Without a classifier nothing is scored.
    plain = run_experiment(dataclasses.replace(config, coral_classifier=None))
    assert np.all(np.isnan(plain.coral_p_aligned)) and plain.summary().coral_flagged_steps is None


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"per_pair": 61}, "per_pair"), ({"directions": 0}, "directions"),
     ({"magnitudes_m": ()}, "magnitudes_m"),
     ({"magnitudes_m": (0.1, 0.3)}, "magnitude_weights")],
)  # fmt: skip
def test_bad_perturbations_name_the_field(kwargs, name):
    with pytest.raises(InputError, match=rf"perturbations\.{name}"):
        Perturbations(**kwargs)
    assert Perturbations(per_pair=60).per_pair == 60  # 5 magnitudes x 4 directions x 3 yaws


def test_monitor_places_a_mounted_lidars_points_on_the_robot(trained):
    """Scans of a lidar 0.2 m forward and turned 90 deg, at the robot's poses, score as the
    centred scans at the lidar's poses; without the mount the same estimates look like a jump."""
    clf, pairs = trained
    a, b = pairs[0]
    mount = np.array([0.2, 0.0, np.pi / 2])
    lidar = LidarSpec(beams=len(a.ranges_m), mount=tuple(mount))
    robot_a, robot_b = (compose(s.pose_world, inverse(mount)) for s in (a, b))
    centred, mounted, unaware = CoralMonitor(clf), CoralMonitor(clf, lidar=lidar), CoralMonitor(clf)
    centred.update(a, a.pose_world)
    mounted.update(a, robot_a)
    unaware.update(a, robot_a)
    want = centred.update(b, b.pose_world).p_aligned
    assert mounted.update(b, robot_b).p_aligned == pytest.approx(want, rel=1e-9)
    assert want >= 0.5 and unaware.update(b, robot_b).flagged
