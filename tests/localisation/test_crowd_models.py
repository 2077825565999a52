"""Sensor models for crowds, under nav2 AMCL's names: the beam model with ``z_short`` and
beam skipping for the likelihood field."""

import math

import numpy as np
import pytest

from testbed.localisation.config import MCLConfig
from testbed.localisation.mcl import MonteCarloLocalizer
from testbed.localisation.sensor_model import (
    beam_end_values,
    beam_model_log_likelihoods,
    beam_skip_log_likelihoods,
    likelihood_at_distance,
    likelihood_field_table,
    scan_log_likelihoods,
)
from tests.helpers import room_grid
from worlds import LidarSpec, Scan
from worlds.raycast import raycast

MAX_M = 10.0


def _hit(cfg, dz):
    return (
        cfg.z_hit
        * math.exp(-0.5 * (dz / cfg.sigma_hit) ** 2)
        / (math.sqrt(2 * math.pi) * cfg.sigma_hit)
    )


def test_beam_model_known_answers():
    cfg = MCLConfig(laser_model_type="beam")
    expected = np.array([[5.0, 5.0, 5.0, np.inf]])
    observed = np.array([5.0, 3.0, np.inf, np.inf])
    got = beam_model_log_likelihoods(expected, observed, cfg, MAX_M)
    rand = cfg.z_rand / MAX_M
    short = cfg.z_short * cfg.lambda_short * math.exp(-cfg.lambda_short * 3.0)
    want = (
        math.log(_hit(cfg, 0.0) + rand)  # a hit where the map says
        + math.log(_hit(cfg, -2.0) + short + rand)  # 2 m short: something in front
        + math.log(_hit(cfg, 5.0) + cfg.z_max)  # no return where the map has a wall
        + math.log(_hit(cfg, 0.0) + cfg.z_max)  # no return, nothing mapped: max both
    )
    assert got[0] == pytest.approx(want, rel=1e-12)


def test_z_short_forgives_short_readings_only():
    base = MCLConfig(laser_model_type="beam", z_short=0.0)
    short = MCLConfig(laser_model_type="beam", z_short=0.3)
    expected = np.full((1, 3), 6.0)
    shortened = np.array([6.0, 2.0, 2.5])
    longer = np.array([6.0, 8.0, 9.0])
    assert beam_model_log_likelihoods(expected, shortened, short, MAX_M)[0] > (
        beam_model_log_likelihoods(expected, shortened, base, MAX_M)[0] + 0.5
    )
    np.testing.assert_allclose(
        beam_model_log_likelihoods(expected, longer, short, MAX_M),
        beam_model_log_likelihoods(expected, longer, base, MAX_M),
        rtol=1e-12,
    )


def test_beam_skipping_keeps_the_beams_most_particles_agree_with():
    cfg = MCLConfig(do_beamskip=True)
    near = -1.0
    values = np.array(
        [
            [0.0, 0.0, -5.0, 0.0],
            [0.0, -5.0, -5.0, 0.0],
            [0.0, -5.0, -5.0, -5.0],
        ]
    )  # beams agreed with by 3, 1, 0, 2 of 3 particles
    kept = beam_skip_log_likelihoods(values, cfg, near, converged=True)
    np.testing.assert_array_equal(kept, values[:, [0, 1, 3]].sum(axis=1))  # > 0.3 agree
    everything = values.sum(axis=1)
    np.testing.assert_array_equal(beam_skip_log_likelihoods(values, cfg, near, False), everything)
    # With 90 % of the beams to be skipped nav2 uses all of them again.
    bad = np.full((3, 10), -5.0)
    bad[:, 0] = 0.0
    np.testing.assert_array_equal(beam_skip_log_likelihoods(bad, cfg, near, True), bad.sum(1))


def test_the_per_beam_values_are_the_kernels_terms():
    grid = room_grid()
    table, _ = likelihood_field_table(grid, MCLConfig(), MAX_M)
    rng = np.random.default_rng(2)
    poses = np.c_[rng.uniform(0.5, 9.5, 30), rng.uniform(0.5, 7.5, 30), rng.uniform(-3, 3, 30)]
    points = rng.uniform(-6.0, 6.0, (17, 2))
    values = beam_end_values(table, 0.1, poses, points)
    np.testing.assert_allclose(
        values.sum(axis=1), scan_log_likelihoods(table, 0.1, poses, points), rtol=1e-12
    )
    cfg = MCLConfig()
    assert likelihood_at_distance(cfg, 0.0, MAX_M) == pytest.approx(table[1:-1, 1:-1].max())


def _person_scan(grid, pose, lidar):
    """An exact scan from ``pose`` with a block of 12 beams cut short by 1.5 m (a person)."""
    ranges = raycast(grid, pose[None, :], lidar)[0]
    ranges[100:112] = 1.5
    return Scan(ranges, lidar.angles(), pose)


def test_beam_skipping_ignores_what_the_map_does_not_explain():
    grid = room_grid()
    lidar = LidarSpec(beams=180, max_range_m=MAX_M, range_noise_std_m=0.0)
    pose = np.array([3.0, 4.0, 0.3])
    scan = _person_scan(grid, pose, lidar)
    rng = np.random.default_rng(0)
    cloud = pose + rng.normal(0.0, [0.05, 0.05, 0.02], (200, 3))
    cfg = MCLConfig(max_beams=180)
    skip = MonteCarloLocalizer(grid, lidar, MCLConfig(max_beams=180, do_beamskip=True), rng=rng)
    plain = MonteCarloLocalizer(grid, lidar, cfg, rng=rng)
    # With the person's beams dropped, the plain field scores what beam skipping does.
    dropped = np.array(scan.ranges_m)
    dropped[100:112] = np.nan
    without = Scan(dropped, scan.angles_rad, pose)
    np.testing.assert_allclose(
        skip.log_likelihoods(cloud, scan), plain.log_likelihoods(cloud, without), rtol=1e-9
    )
    assert np.all(plain.log_likelihoods(cloud, scan) < skip.log_likelihoods(cloud, scan))


def test_the_beam_model_localises_in_a_room_with_a_person_in_view():
    grid = room_grid()
    lidar = LidarSpec(beams=180, max_range_m=MAX_M, range_noise_std_m=0.0)
    truth = np.array([3.0, 4.0, 0.3])
    mcl = MonteCarloLocalizer(
        grid,
        lidar,
        MCLConfig(laser_model_type="beam", max_particles=300, min_particles=100),
        rng=np.random.default_rng(1),
    )
    mcl.init_pose(truth + np.array([0.3, -0.2, 0.05]), np.diag([0.1, 0.1, 0.01]))
    mcl.update(np.zeros(3), _person_scan(grid, truth, lidar))
    for k in range(1, 9):  # turn on the spot, the person always in view
        turn = np.array([0.0, 0.0, 0.25 * k])
        mcl.update(turn, _person_scan(grid, truth + turn, lidar))
    mean, _ = mcl.estimate()
    assert np.hypot(*(mean[:2] - truth[:2])) < 0.1


def test_the_defaults_are_the_plain_likelihood_field():
    cfg = MCLConfig()
    assert cfg.plain_likelihood_field
    assert (cfg.z_short, cfg.z_max, cfg.lambda_short) == (0.05, 0.05, 0.1)  # nav2's defaults
    assert (cfg.beam_skip_distance, cfg.beam_skip_threshold) == (0.5, 0.3)
    assert cfg.beam_skip_error_threshold == 0.9
