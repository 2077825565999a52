"""The SLAM benchmark's relations metric against hand-computed cases; bad relations files."""

from __future__ import annotations

import math

import numpy as np
import pytest

from testbed.io.relations import (
    Relations,
    interpolate_poses,
    read_relations,
    relation_errors,
    relations_metric,
)
from worlds.errors import InputError


def _write(path, rows):
    path.write_text(
        "# timestamp1 timestamp2 x y z roll pitch yaw\n"
        + "".join(" ".join(f"{v:.9f}" for v in row) + "\n" for row in rows)
    )
    return path


def test_a_hand_computed_relation(tmp_path):
    # The robot at (0, 0, 0) at t = 0 and at (1, 1, pi/2) at t = 2; the relation expects
    # (1, 1, pi/2) in the frame at t = 0 -> no error. A relation 0 -> 1 interpolates
    # (0.5, 0.5, pi/4); expected (0.5, 0.4, pi/4 + 0.1): the error pose is
    # (0.5, 0.5, pi/4) * (0.5, 0.4, pi/4 + 0.1)^-1, computed by hand below.
    t = np.array([0.0, 2.0])
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, math.pi / 2]])
    rel = read_relations(
        _write(
            tmp_path / "r.relations",
            [[0, 2, 1, 1, 0, 0, 0, math.pi / 2], [0, 1, 0.5, 0.4, 0, 0, 0, math.pi / 4 + 0.1]],
        )
    )
    trans, rot = relation_errors(rel, t, poses)
    # inverse of (0.5, 0.4, a) with a = pi/4 + 0.1: rotation -a, translation
    # -R(-a) (0.5, 0.4); then (0.5, 0.5, pi/4) composed with it.
    a = math.pi / 4 + 0.1
    ix = -(math.cos(a) * 0.5 + math.sin(a) * 0.4)
    iy = -(-math.sin(a) * 0.5 + math.cos(a) * 0.4)
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    ex, ey = 0.5 + c * ix - s * iy, 0.5 + s * ix + c * iy
    np.testing.assert_allclose(trans, [0.0, math.hypot(ex, ey)], atol=1e-9)
    np.testing.assert_allclose(rot, [0.0, 0.1], atol=1e-9)
    m = relations_metric(rel, t, poses)
    e = math.hypot(ex, ey)
    assert m.count == 2
    np.testing.assert_allclose(m.trans_m, [e / 2, e / math.sqrt(2)], atol=1e-9)
    np.testing.assert_allclose(m.trans_sq_m2, [e * e / 2, e * e / math.sqrt(2)], atol=1e-9)
    np.testing.assert_allclose(m.rot_deg, [math.degrees(0.05), math.degrees(0.1) / 2**0.5])


def test_yaw_is_interpolated_along_the_shorter_arc():
    t = np.array([0.0, 1.0])
    poses = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, -3.0]])
    got = interpolate_poses(t, poses, [0.5])
    assert abs(abs(got[0, 2]) - math.pi) < 1e-9


def test_a_translation_error_alone():
    t = np.array([0.0, 1.0])
    poses = np.array([[2.0, 1.0, 0.5], [2.0 + math.cos(0.5), 1.0 + math.sin(0.5), 0.5]])
    rel = read_relations_rows([[0.0, 1.0, 1.1, 0.0, 0, 0, 0, 0.0]])
    trans, rot = relation_errors(rel, t, poses)
    np.testing.assert_allclose(trans, [0.1], atol=1e-12)
    np.testing.assert_allclose(rot, [0.0], atol=1e-12)


def read_relations_rows(rows):
    a = np.array(rows, dtype=float)
    return Relations(a[:, 0], a[:, 1], a[:, [2, 3, 7]])


def test_stamps_outside_the_log_are_one_error(tmp_path):
    path = _write(tmp_path / "r.relations", [[0, 1, 0, 0, 0, 0, 0, 0], [5, 9, 0, 0, 0, 0, 0, 0]])
    with pytest.raises(InputError, match=r"2 relation stamps \(first 5.000000 s\) fall outside"):
        relation_errors(read_relations(path), np.array([0.0, 4.0]), np.zeros((2, 3)), path)


@pytest.mark.parametrize(
    ("text", "words"), [("1 2 3\n", "eight numbers"), ("# only a comment\n", "no relations")]
)
def test_bad_relations_files(tmp_path, text, words):
    path = tmp_path / "bad.relations"
    path.write_text(text)
    with pytest.raises(InputError, match=words):
        read_relations(path)


def test_the_shipped_aces_relations_read(shared_data):
    rel = read_relations(shared_data / "laser" / "raw" / "aces.relations")
    assert len(rel) == 1279
    np.testing.assert_allclose(
        [rel.t1_s[0], rel.t2_s[0], *rel.expected[0]],
        [90.239599, 90.719599, 0.42233, -0.00075, 0.01726],
    )
