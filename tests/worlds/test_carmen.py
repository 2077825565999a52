"""CARMEN log reader: known answers on tiny hand-written logs, errors naming the line, and
one real corrected log."""

import gzip

import numpy as np
import pytest

from worlds.carmen import NO_RETURN_BAND_M, read_carmen
from worlds.errors import InputError
from worlds.se2 import relative

# Two scans of 4 beams; the ODOM lines re-anchor to each scan and move between them.
TINY_LOG = """\
# message formats defined: PARAM SYNC ODOM FLASER
PARAM robot_frontlaser_offset 0.0 nohost 0
ODOM 0 0 0 0 0 0 0.5 host 0.5
FLASER 4 1.0 2.0 81.9 3.0 1.0 2.0 0.5 1.0 2.0 0.5 10.0 host 10.0
ODOM 1.0 2.0 0.5 0 0 0 0 host 0
NEFF 12
ODOM 1.1 2.0 0.5 0 0 0 10.5 host 10.5
ODOM 1.3 2.1 0.6 0 0 0 10.9 host 10.9
FLASER 4 1.5 81.9 2.5 0.5 1.2 2.1 0.6 1.2 2.1 0.6 11.0 host 11.0
ODOM 1.2 2.1 0.6 0 0 0 0 host 0
"""


def write(tmp_path, text, name="tiny.log"):
    path = tmp_path / name
    if name.endswith(".gz"):
        with gzip.open(path, "wt") as f:
            f.write(text)
    else:
        path.write_text(text)
    return path


@pytest.mark.parametrize("name", ["tiny.log", "tiny.log.gz"])
def test_reads_scans_with_corrected_poses(tmp_path, name):
    log = read_carmen(write(tmp_path, TINY_LOG, name))
    assert log.name == "tiny"
    assert len(log) == 2
    np.testing.assert_allclose(log.poses(), [[1.0, 2.0, 0.5], [1.2, 2.1, 0.6]])
    first = log.scans[0]
    assert first.stamp_s == 10.0
    # 4 beams spread evenly over the half circle, right to left, both ends included.
    np.testing.assert_allclose(first.angles_rad, np.linspace(-np.pi / 2, np.pi / 2, 4))
    # The largest reading (81.9) is the no-return code.
    assert log.max_range_m == pytest.approx(81.9 - NO_RETURN_BAND_M)
    np.testing.assert_array_equal(first.ranges_m, [1.0, 2.0, np.inf, 3.0])
    assert first.points().shape == (3, 2)


def test_odometry_increment_between_scans(tmp_path):
    log = read_carmen(write(tmp_path, TINY_LOG))
    # From the re-anchor after scan 0 to the last ODOM before scan 1.
    expected = relative(np.array([1.0, 2.0, 0.5]), np.array([1.3, 2.1, 0.6]))
    np.testing.assert_allclose(log.odom_delta, [expected])


def test_explicit_max_range(tmp_path):
    log = read_carmen(write(tmp_path, TINY_LOG), max_range_m=2.5)
    np.testing.assert_array_equal(log.scans[0].ranges_m, [1.0, 2.0, np.inf, np.inf])


@pytest.mark.parametrize(
    ("bad_line", "words"),
    [
        ("FLASER 4 1.0 2.0 oops 3.0 1.0 2.0 0.5 1.0 2.0 0.5 10.0 host 10.0", "non-numeric"),
        ("FLASER 4 1.0 2.0 3.0", "at least"),
        ("FLASER x", "beam count"),
        ("FLASER 4 1.0 2.0 nan 3.0 1.0 2.0 0.5 1.0 2.0 0.5 10.0 host 10.0", "NaN"),
        ("FLASER 4 1.0 -2.0 1.0 3.0 1.0 2.0 0.5 1.0 2.0 0.5 10.0 host 10.0", "negative"),
        ("ODOM 1.0 2.0", "ODOM"),
        ("ODOM 1.0 two 0.5 0 0 0 0 host 0", "non-numeric"),
    ],
)
def test_malformed_line_names_its_number(tmp_path, bad_line, words):
    lines = TINY_LOG.splitlines()
    lines.insert(5, bad_line)  # becomes line 6
    path = write(tmp_path, "\n".join(lines) + "\n")
    with pytest.raises(InputError, match="line 6") as info:
        read_carmen(path)
    assert words in str(info.value)
    assert str(path) in str(info.value)


def test_missing_file_and_empty_log(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_carmen(tmp_path / "nope.log")
    with pytest.raises(InputError, match="no FLASER"):
        read_carmen(write(tmp_path, "# only a comment\nODOM 0 0 0 0 0 0 0 h 0\n"))


def test_real_intel_log(shared_data):
    log = read_carmen(shared_data / "laser" / "intel-corrected.log.gz")
    assert len(log) == 910
    assert all(s.ranges_m.shape == (180,) for s in log.scans)
    # Max-range codes (81.83 m) are dropped, real returns kept.
    finite = np.concatenate([s.ranges_m[s.valid] for s in log.scans])
    assert finite.max() < 81.0
    assert 0.9 < np.mean([s.valid.mean() for s in log.scans]) < 1.0
    steps = np.hypot(*np.diff(log.poses()[:, :2], axis=0).T)
    assert 0.3 < steps.mean() < 0.8  # README: mean step 0.55 m
    # Odometry and the SLAM poses agree to within a few decimetres per step.
    rel = relative(log.poses()[:-1], log.poses()[1:])
    gap = np.hypot(*(rel[:, :2] - log.odom_delta[:, :2]).T)
    assert np.median(gap) < 0.1
