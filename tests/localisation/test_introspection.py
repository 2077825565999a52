"""The introspection monitor: each component rises with the error; the combiner's file."""

import json

import numpy as np
import pytest
from helpers import box_world

from quality.alignability.layers import AlignabilityConfig, build_alignability_map
from testbed.experiments.runner import localiser_rng
from testbed.localisation.config import MCLConfig
from testbed.localisation.introspection import (
    COMPONENTS,
    FEATURES,
    IntrospectionMonitor,
    fit_combiner,
    load_combiner,
    monitor_features,
    train_map_classifier,
    worst_std_m,
)
from testbed.localisation.mcl import MonteCarloLocalizer
from worlds import LidarSpec, OccupancyGrid, Scan
from worlds.errors import InputError
from worlds.raycast import raycast
from worlds.se2 import compose

LIDAR = LidarSpec(beams=90, max_range_m=8.0)
# Poses in box_world's open middle, facing different ways.
POSES = np.array([[5.0, 4.0, 0.0], [8.5, 4.5, 1.2], [1.5, 3.5, -2.0], [6.0, 3.8, 2.5]])


@pytest.fixture(scope="module")
def monitor():
    grid = OccupancyGrid.from_world(box_world(), 0.05)
    rng = np.random.default_rng(0)
    classifier = train_map_classifier(grid, LIDAR, 40, rng)
    layers = build_alignability_map(grid, LIDAR, AlignabilityConfig(resolution_m=1.0))
    mcl = MonteCarloLocalizer(
        grid, LIDAR, MCLConfig(min_particles=100, max_particles=100), rng=localiser_rng(0)
    )
    return IntrospectionMonitor(grid, LIDAR, classifier, layers, mcl.log_likelihoods)


def scans_at(grid, poses, seed=1):
    ranges = LIDAR.corrupt(raycast(grid, poses, LIDAR), np.random.default_rng(seed))
    return [Scan(r, LIDAR.angles()) for r in ranges]


def test_scan_to_map_coral_and_likelihood_see_an_offset_estimate(monitor):
    cov = np.diag([0.01, 0.01, 0.001])
    offset = np.array([0.5, -0.3, 0.05])
    for scan, pose in zip(scans_at(monitor.grid, POSES), POSES, strict=True):
        right = monitor.components(scan, pose, cov)
        wrong = monitor.components(scan, pose + offset, cov)
        assert right[0] < 0.5 < wrong[0]  # CorAl: aligned at the truth, not 0.58 m off
        assert wrong[1] > right[1]  # the likelihood badness
        assert right[3] == wrong[3] == pytest.approx(np.log(0.1))


def test_covariance_component_is_the_log_worst_std(monitor):
    scan = scans_at(monitor.grid, POSES[:1])[0]
    cov = np.array([[0.04, 0.0, 0.0], [0.0, 0.25, 0.0], [0.0, 0.0, 0.01]])
    c = monitor.components(scan, POSES[0], cov)
    assert worst_std_m(cov) == pytest.approx(0.5)
    assert c[3] == pytest.approx(np.log(0.5))


def test_combiner_ranks_by_the_informative_component_and_round_trips(tmp_path):
    rng = np.random.default_rng(3)
    err = rng.uniform(0.0, 1.0, 400)
    comps = rng.normal(size=(400, len(FEATURES)))
    comps[:, 1] += 4.0 * (err > 0.3)  # only the likelihood knows
    combiner = fit_combiner(comps, err, 0.3)
    assert np.argmax(np.abs(combiner.weights)) == 1
    risk = combiner.risk(comps)
    assert risk[err > 0.3].mean() > 0.8 > 0.2 > risk[err <= 0.3].mean()
    again = load_combiner(combiner.save(tmp_path / "c.json"))
    np.testing.assert_allclose(again.risk(comps), risk)


def test_bad_combiner_files_name_the_field(tmp_path):
    with pytest.raises(InputError, match=r"monitor\.combiner"):
        load_combiner(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"components": ["x"], "mean": [0.0]}))
    with pytest.raises(InputError, match="components"):
        load_combiner(bad)
    with pytest.raises(InputError, match="with and without"):
        fit_combiner(np.zeros((5, len(FEATURES))), np.zeros(5), 0.3)


def test_features_add_moving_averages_that_start_at_the_first_check():
    c = np.zeros((30, len(COMPONENTS)))
    c[10:, 0] = 1.0  # CorAl says misaligned from check 10 on
    f = monitor_features(c, memory_checks=10)
    assert f.shape == (30, len(FEATURES))
    np.testing.assert_array_equal(f[:, :4], c)
    avg = f[:, 4]
    assert np.all(avg[:10] == 0.0) and np.all(np.diff(avg[10:]) > 0.0)
    assert avg[10] == pytest.approx(0.1) and avg[-1] < 1.0
    np.testing.assert_allclose(monitor_features(np.ones((3, 4)))[:, 4:], 1.0)


def test_a_mounted_lidar_is_checked_where_it_sits_on_the_robot(monitor):
    """The monitor of a lidar 0.3 m forward and turned 90 deg scores a robot pose as the
    centred monitor scores the lidar's own pose; read as centred, the same scans look
    misaligned."""
    mount = (0.3, 0.0, np.pi / 2)
    lidar = LidarSpec(beams=90, max_range_m=8.0, mount=mount)
    mounted = IntrospectionMonitor(
        monitor.grid, lidar, monitor.classifier, monitor.layers, monitor.log_likelihood
    )
    cov = np.diag([0.01, 0.01, 0.001])
    sensors = compose(POSES, mount)
    for scan, robot, sensor in zip(scans_at(monitor.grid, sensors), POSES, sensors, strict=True):
        centred = monitor.components(scan, sensor, cov)
        got = mounted.components(scan, robot, cov)
        np.testing.assert_allclose(got[0], centred[0], rtol=1e-9)
        assert got[0] < 0.5 < monitor.components(scan, robot, cov)[0]
