"""Scan pairs: pair indices, error offsets and the ICP that refines a pair's aligned pose."""

import numpy as np
import pytest
from helpers import box_world

from quality.coral.entropy import coral
from quality.coral.scan_pairs import error_offsets, pair_indices, refine_pose
from testbed.studies.coral import SimScans, simulate_scans
from worlds.se2 import compose, relative

SIM = SimScans(spacing_m=0.2)


@pytest.fixture(scope="module")
def box_scans():
    return simulate_scans(box_world(), SIM, np.random.default_rng(0))


def test_pair_indices_known_answers():
    poses = np.column_stack([np.arange(8.0), np.zeros(8), np.zeros(8)])
    np.testing.assert_array_equal(pair_indices(poses, "consecutive", 3.0)[:2], [[0, 1], [1, 2]])
    np.testing.assert_array_equal(
        pair_indices(poses, "distant", 3.0), [[0, 3], [1, 4], [2, 5], [3, 6], [4, 7]]
    )


def test_error_offsets_have_the_asked_magnitudes():
    off = error_offsets(50, (0.05, 0.3, 1.0), np.random.default_rng(0))
    assert off.shape == (50, 3, 3)
    np.testing.assert_allclose(
        np.hypot(off[..., 0], off[..., 1]), np.tile([0.05, 0.3, 1.0], (50, 1))
    )
    assert np.all(off[..., 2] == 0.0)


def test_refine_pose_recovers_a_known_offset(box_scans):
    a, b = box_scans.scans[10], box_scans.scans[11]
    wrong = compose(b.pose_world, [0.06, -0.04, 0.015])
    fixed = refine_pose(a.points_world(), b.points(), wrong, gate_m=0.3)
    err = relative(b.pose_world, fixed)
    # From 7 cm / 0.9 deg off to within a centimetre and a quarter degree.
    assert np.hypot(err[0], err[1]) < 0.01 and abs(err[2]) < 0.005
    assert coral(a.points_world(), b.points_world()).valid
