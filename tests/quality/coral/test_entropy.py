"""CorAl on synthetic clouds: known answers, monotonic growth with misalignment, a per-point
reference, and defined results for bad input."""

import numpy as np
import pytest

from quality.coral.entropy import ENTROPY_CONST_2D, Coral, coral, coral_radii
from quality.coral.scorers import point_to_line, point_to_point
from worlds.errors import InputError
from worlds.se2 import transform_points


def test_identical_clouds_joint_equals_separate(room_cloud):
    pts = room_cloud(np.random.default_rng(0))
    r = coral(pts, pts, radius_m=0.3)
    assert r.valid
    assert r.overlap == 1.0
    np.testing.assert_allclose(r.point_joint, r.point_separate, atol=1e-9)
    assert r.joint == pytest.approx(r.separate, abs=1e-9)


def test_difference_grows_monotonically_with_offset(room_cloud):
    rng = np.random.default_rng(1)
    a, b = room_cloud(rng), room_cloud(rng)  # two independent "scans" of the same room
    direction = np.array([np.cos(0.4), np.sin(0.4)])
    diffs = [
        coral(a, b + d * direction, radius_m=0.3).diff for d in (0.0, 0.03, 0.06, 0.1, 0.15, 0.2)
    ]
    assert np.all(np.diff(diffs) > 0.0), diffs
    assert abs(diffs[0]) < 0.1 * diffs[-1]


def test_per_point_entropies_match_direct_covariances(room_cloud):
    rng = np.random.default_rng(2)
    a = room_cloud(rng)
    b = room_cloud(rng) + np.array([0.05, 0.02])
    radius, noise = 0.3, 0.02
    r = coral(a, b, radius_m=radius, noise_std_m=noise)
    union = np.concatenate([a, b])
    own = np.concatenate([np.zeros(len(a)), np.ones(len(b))])
    for q in rng.choice(np.flatnonzero(r.point_scored), 12, replace=False):
        near = np.hypot(*(union - union[q]).T) <= radius
        for mask, value in (
            (near, r.point_joint[q]),
            (near & (own == own[q]), r.point_separate[q]),
        ):
            cov = np.cov(union[mask].T, bias=True) + noise**2 * np.eye(2)
            expected = ENTROPY_CONST_2D + 0.5 * np.log(np.linalg.det(cov))
            assert value == pytest.approx(expected, abs=1e-9)


def test_straight_wall_has_finite_entropy():
    x = np.linspace(0.0, 3.0, 100)
    wall = np.column_stack([x, np.zeros_like(x)])  # exactly collinear: singular covariance
    r = coral(wall, wall + np.array([0.0, 0.05]), radius_m=0.3)
    assert r.valid and np.isfinite(r.joint) and np.isfinite(r.separate)
    assert r.diff > 0.0


def test_rigid_motion_of_both_clouds_changes_nothing(room_cloud):
    rng = np.random.default_rng(3)
    a, b = room_cloud(rng), room_cloud(rng) + np.array([0.07, -0.03])
    pose = np.array([12.0, -7.5, 1.1])
    r0 = coral(a, b, radius_m=0.3)
    r1 = coral(transform_points(pose, a), transform_points(pose, b), radius_m=0.3)
    np.testing.assert_allclose(r1.point_joint, r0.point_joint, atol=1e-7)
    np.testing.assert_allclose(r1.point_separate, r0.point_separate, atol=1e-7)


def test_per_point_difference_points_at_the_misaligned_region(room_cloud):
    rng = np.random.default_rng(4)
    a = room_cloud(rng)
    b = room_cloud(rng)
    pillar = (b[:, 0] > 1.8) & (b[:, 0] < 3.2) & (b[:, 1] > 1.3) & (b[:, 1] < 2.7)
    b[pillar] += [0.15, 0.1]  # only the pillar moved (say, a misplaced object)
    r = coral(a, b, radius_m=0.3)
    d = r.point_diff[len(a) :]
    assert np.nanmedian(d[pillar]) > 5.0 * np.nanmedian(d[~pillar])


def test_overlap_is_the_scored_fraction(room_cloud):
    rng = np.random.default_rng(5)
    a = room_cloud(rng)
    right = a[a[:, 0] > 3.0]  # a second scan seeing only the right half
    r = coral(a, right, radius_m=0.3)
    assert r.valid
    n_scored = np.count_nonzero(r.point_scored)
    assert r.overlap == pytest.approx(n_scored / (len(a) + len(right)))
    # Points of the left half have no neighbour from the second cloud.
    assert not r.point_scored[: len(a)][a[:, 0] < 2.5].any()


@pytest.mark.parametrize(
    ("a", "b"),
    [
        (np.zeros((0, 2)), np.zeros((0, 2))),
        (np.zeros((0, 2)), np.array([[1.0, 2.0], [1.1, 2.0]])),
        (np.array([[0.0, 0.0]]), np.array([[0.01, 0.0]])),
        (np.full((5, 2), np.nan), np.zeros((5, 2))),
        ([], []),
    ],
    ids=["both-empty", "one-empty", "single-points", "all-nan", "empty-lists"],
)
def test_degenerate_input_gives_invalid_result(a, b):
    r = coral(a, b)
    assert not r.valid
    assert r.overlap == 0.0
    assert np.isnan(r.joint) and np.isnan(r.separate)
    assert Coral().features(a, b).shape == (len(Coral.feature_names),)
    assert np.all(np.isnan(Coral().features(a, b)))


def test_no_overlap_gives_invalid_result(room_cloud):
    rng = np.random.default_rng(6)
    a = room_cloud(rng)
    r = coral(a, a + np.array([100.0, 0.0]))
    assert not r.valid and r.overlap == 0.0 and not r.point_scored.any()
    assert not point_to_point(a, a + np.array([100.0, 0.0])).valid
    assert not point_to_line(a, a + np.array([100.0, 0.0])).valid


def test_nan_points_are_ignored_and_reported_unscored(room_cloud):
    rng = np.random.default_rng(7)
    a, b = room_cloud(rng), room_cloud(rng)
    a_nan = a.copy()
    a_nan[[3, 50, 200]] = np.nan
    clean = coral(np.delete(a, [3, 50, 200], axis=0), b)
    r = coral(a_nan, b)
    assert r.valid
    assert not r.point_scored[[3, 50, 200]].any()
    assert r.joint == pytest.approx(clean.joint) and r.separate == pytest.approx(clean.separate)


def test_radii_from_one_query_equal_single_radius_calls(room_cloud):
    rng = np.random.default_rng(11)
    a, b = room_cloud(rng), room_cloud(rng) + np.array([0.04, -0.03])
    radii = (0.5, 0.2, 0.3)
    for radius, r in zip(radii, coral_radii(a, b, radii), strict=True):
        one = coral(a, b, radius_m=radius)
        # The same sums in another order: equal to rounding.
        np.testing.assert_allclose(r.point_joint, one.point_joint, rtol=1e-12)
        np.testing.assert_allclose(r.point_separate, one.point_separate, rtol=1e-12)
        assert r.overlap == one.overlap
        assert (r.joint, r.separate) == pytest.approx((one.joint, one.separate), rel=1e-12)
    # A wider radius sees more of each surface: more points pass the overlap rule.
    small, wide = Coral().scores(a, b)
    assert wide.overlap >= small.overlap
    f = dict(zip(Coral.feature_names, Coral().features(a, b), strict=True))
    assert (f["joint"], f["separate"], f["overlap"]) == (small.joint, small.separate, small.overlap)
    assert (f["joint_wide"], f["separate_wide"]) == (wide.joint, wide.separate)
    assert f["median_diff"] == np.median(small.point_diff[small.point_scored])


def test_far_apart_copies_score_as_the_pair_alone(room_cloud):
    # A second copy of the pair 1000 km away: more cells than the search bins per axis,
    # so its cells are wider than the radius; each copy still scores as the pair alone.
    rng = np.random.default_rng(13)
    a, b = room_cloud(rng), room_cloud(rng) + np.array([0.04, -0.03])
    far = np.array([1e6, -2e6])
    alone = coral_radii(a, b, (0.3, 0.5))
    both = coral_radii(np.concatenate([a, a + far]), np.concatenate([b, b + far]), (0.3, 0.5))
    for one, two in zip(alone, both, strict=True):
        na = len(a)
        for copy in (slice(0, na), slice(na, 2 * na)):
            np.testing.assert_allclose(two.point_joint[copy], one.point_joint[:na], rtol=1e-6)
            np.testing.assert_allclose(two.point_separate[copy], one.point_separate[:na], rtol=1e-6)
        assert two.overlap == one.overlap


def test_low_overlap_pair_keeps_its_features(room_cloud):
    # Two clouds that share one short stretch of wall: below min_overlap, yet scored.
    rng = np.random.default_rng(12)
    a = room_cloud(rng)
    wall = np.column_stack([np.arange(0.0, 0.4, 0.04), np.zeros(10)])
    far = np.column_stack([np.full(200, 50.0), np.arange(200) * 0.04])
    b = np.concatenate([wall, far])
    r = coral(a, b)
    assert 0.0 < r.overlap < 0.1 and not r.valid
    f = Coral().features(a, b)
    assert np.all(np.isfinite(f))
    assert f[Coral.feature_names.index("overlap")] == pytest.approx(r.overlap)


def test_bad_shapes_and_parameters_raise():
    with pytest.raises(InputError, match="points_a"):
        coral(np.zeros((4, 3)), np.zeros((4, 2)))
    with pytest.raises(InputError):
        coral(np.zeros((4, 2)), np.zeros((4, 2)), radius_m=0.0)
    with pytest.raises(InputError):
        coral_radii(np.zeros((4, 2)), np.zeros((4, 2)), ())
