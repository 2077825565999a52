"""Properties of the SE(2) helpers in :mod:`worlds.se2`."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from worlds.se2 import (
    Pose2,
    as_poses,
    compose,
    inverse,
    relative,
    segment_lengths,
    transform_points,
    wrap_angle,
    wrap_scalar,
)

# Positions up to a kilometre: float error in x, y stays near 1e3 * eps ~ 2e-13 m.
XY_LIMIT_M = 1e3
YAW_LIMIT_RAD = 10.0
# Loose enough for a few compositions of kilometre-scale poses, tight enough to catch
# any sign or ordering slip (those give errors of order metres or radians).
ATOL_XY_M = 1e-8
ATOL_YAW_RAD = 1e-9

# Enough to hit the edge cases hypothesis favours (0, bounds, near-equal values) while
# keeping the module around two seconds.
EXAMPLES = settings(max_examples=100, deadline=None)
WRAP_EXAMPLES = settings(max_examples=200, deadline=None)

xy = st.floats(-XY_LIMIT_M, XY_LIMIT_M, allow_nan=False, allow_infinity=False)


# Yaw is drawn on the position scale and shrunk by this factor, so one array strategy
# covers whole poses (much faster to generate than one strategy per column).
YAW_PER_XY = YAW_LIMIT_RAD / XY_LIMIT_M


def _poses(shape: tuple[int, ...]) -> st.SearchStrategy[np.ndarray]:
    """Finite poses of ``shape + (3,)``: |x|, |y| <= 1e3 m, yaw in [-10, 10] rad."""
    return hnp.arrays(float, (*shape, 3), elements=xy).map(
        lambda p: np.concatenate([p[..., :2], p[..., 2:] * YAW_PER_XY], axis=-1)
    )


rows = st.integers(1, 8)


def pose_arrays(n: int | None = None) -> st.SearchStrategy[np.ndarray]:
    """``(N, 3)`` pose arrays."""
    return _poses((n,)) if n is not None else rows.flatmap(lambda k: _poses((k,)))


def pose_stacks(m: int) -> st.SearchStrategy[tuple[np.ndarray, ...]]:
    """``m`` pose arrays of the same shape ``(N, 3)``."""
    return rows.flatmap(lambda k: _poses((m, k))).map(tuple)


def pose_pairs() -> st.SearchStrategy[tuple[np.ndarray, ...]]:
    return pose_stacks(2)


def pose_triples() -> st.SearchStrategy[tuple[np.ndarray, ...]]:
    return pose_stacks(3)


def angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Signed angular difference ``a - b`` in (-pi, pi]; yaws are equal modulo 2*pi."""
    return wrap_angle(np.asarray(a) - np.asarray(b))


def assert_poses_close(got: np.ndarray, want: np.ndarray) -> None:
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape
    np.testing.assert_allclose(got[..., :2], want[..., :2], rtol=0, atol=ATOL_XY_M)
    np.testing.assert_allclose(angle_diff(got[..., 2], want[..., 2]), 0.0, atol=ATOL_YAW_RAD)


def assert_same_poses_to_rounding(got: np.ndarray, want: np.ndarray, atol_xy_m: float) -> None:
    """The one-pose path (libm's cos and sin) against the array path (numpy's, SIMD kernels
    on AVX-512): each within 1 ulp of the exact value, so 2 ulps (4.4e-16) apart, times
    the coordinates they multiply; x, y may cancel to near 0, hence ``atol_xy_m``. Yaws
    take the same additions and wrap on both paths, rounded at the scale of the sum
    wrapped (up to 80 rad here, ulp 1.4e-14): 1e-13; a yaw on the other side of +-pi
    would be 2 pi off."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape
    np.testing.assert_allclose(got[..., :2], want[..., :2], rtol=1e-12, atol=atol_xy_m)
    np.testing.assert_allclose(got[..., 2], want[..., 2], rtol=1e-12, atol=1e-13)


def assert_in_range(a: np.ndarray) -> None:
    a = np.asarray(a)
    assert np.all(a > -np.pi), a[a <= -np.pi]
    assert np.all(a <= np.pi), a[a > np.pi]


# --- wrap_angle -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("angle", "want"),
    [
        (0.0, 0.0),
        (np.pi, np.pi),
        (-np.pi, np.pi),
        (3 * np.pi, np.pi),
        (-3 * np.pi, np.pi),
        (2 * np.pi, 0.0),
        (-2 * np.pi, 0.0),
        (np.pi / 2, np.pi / 2),
        (-np.pi / 2, -np.pi / 2),
        (3 * np.pi / 2, -np.pi / 2),
        (-3 * np.pi / 2, np.pi / 2),
        (-1e-300, -1e-300),
        (1e-300, 1e-300),
        (-5e-324, -5e-324),
    ],
)
def test_wrap_angle_known_values(angle: float, want: float) -> None:
    got = wrap_angle(angle)
    assert_in_range(got)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_wrap_angle_tiny_negative_stays_negative() -> None:
    # Wrapping -1e-300 naively gives 2*pi - 1e-300 == 2*pi, i.e. the wrong branch.
    got = wrap_angle(-1e-300)
    assert got == -1e-300
    assert np.signbit(got)


@pytest.mark.parametrize(
    "angle",
    [
        np.nextafter(-np.pi, -np.inf),
        np.nextafter(-np.pi, np.inf),
        np.nextafter(np.pi, np.inf),
        np.nextafter(np.pi, -np.inf),
        -np.pi - 1e-15,
        1e6,
        -1e6,
        1e15,
        -1e15,
        1e300,
        -1e300,
    ],
)
def test_wrap_angle_edge_values_in_range(angle: float) -> None:
    got = wrap_angle(angle)
    assert_in_range(got)
    # Equal modulo 2*pi: the difference is a whole number of turns (relative to |angle|,
    # since a float of size 1e6 only carries ~1e-10 rad of resolution).
    turns = (angle - got) / (2 * np.pi)
    if abs(angle) < 1e12:
        assert abs(turns - np.round(turns)) * 2 * np.pi <= 1e-15 * max(1.0, abs(angle)) * 8


def test_wrap_angle_large_known_answer() -> None:
    # 1e6 rad is 159154.94 turns, so the nearest whole number of turns is 159155.
    np.testing.assert_allclose(wrap_angle(1e6), 1e6 - 159155 * 2 * np.pi, atol=1e-9)
    np.testing.assert_allclose(wrap_angle(-1e6), -(1e6 - 159155 * 2 * np.pi), atol=1e-9)


@pytest.mark.parametrize("shape", [(), (0,), (1,), (7,), (3, 4), (2, 3, 5)])
def test_wrap_angle_keeps_shape(shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(0)
    a = rng.uniform(-50.0, 50.0, size=shape)
    got = wrap_angle(a)
    assert got.shape == a.shape
    assert got.dtype == np.float64
    assert_in_range(got)


def test_wrap_angle_accepts_lists_and_does_not_edit_input() -> None:
    a = np.array([4.0, -4.0, 0.5])
    before = a.copy()
    got = wrap_angle(a)
    np.testing.assert_array_equal(a, before)
    np.testing.assert_allclose(got, [4.0 - 2 * np.pi, -4.0 + 2 * np.pi, 0.5])
    np.testing.assert_allclose(wrap_angle([4.0, -4.0, 0.5]), got)


angles = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False) | st.sampled_from(
    [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, -1e-300, 1e-300, 0.0, -0.0, 2 * np.pi]
)


@WRAP_EXAMPLES
@given(hnp.arrays(float, hnp.array_shapes(min_dims=0, max_dims=3, max_side=5), elements=angles))
def test_wrap_angle_range_and_idempotent(a: np.ndarray) -> None:
    w = wrap_angle(a)
    assert w.shape == a.shape
    assert_in_range(w)
    # Bit-for-bit idempotent.
    np.testing.assert_array_equal(wrap_angle(w), w)


@WRAP_EXAMPLES
@given(st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False))
def test_wrap_angle_is_angle_mod_two_pi(a: float) -> None:
    w = float(wrap_angle(a))
    turns = (a - w) / (2 * np.pi)
    # The result differs from the input by whole turns, up to the float resolution of a.
    assert abs(turns - round(turns)) * 2 * np.pi <= 1e-15 * max(1.0, abs(a)) * 8
    # Same direction as the input.
    assert np.cos(w) == pytest.approx(np.cos(a), abs=1e-9)
    assert np.sin(w) == pytest.approx(np.sin(a), abs=1e-9)


@WRAP_EXAMPLES
@given(st.floats(-np.pi, np.pi, allow_nan=False, exclude_min=True))
def test_wrap_angle_identity_inside_range(a: float) -> None:
    assert wrap_angle(a) == a


# --- compose / inverse / relative ------------------------------------------------------


@EXAMPLES
@given(pose_arrays())
def test_compose_with_inverse_is_identity(p: np.ndarray) -> None:
    identity = np.zeros_like(p)
    assert_poses_close(compose(p, inverse(p)), identity)
    assert_poses_close(compose(inverse(p), p), identity)


@EXAMPLES
@given(pose_arrays())
def test_inverse_is_an_involution(p: np.ndarray) -> None:
    assert_poses_close(inverse(inverse(p)), p)


@EXAMPLES
@given(pose_pairs())
def test_relative_inverts_compose(ab: tuple[np.ndarray, np.ndarray]) -> None:
    a, b = ab
    assert_poses_close(compose(a, relative(a, b)), b)


@EXAMPLES
@given(pose_pairs())
def test_relative_of_composed_is_delta(ad: tuple[np.ndarray, np.ndarray]) -> None:
    a, d = ad
    assert_poses_close(relative(a, compose(a, d)), d)


@EXAMPLES
@given(pose_triples())
def test_compose_is_associative(abc: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    a, b, c = abc
    assert_poses_close(compose(compose(a, b), c), compose(a, compose(b, c)))


@EXAMPLES
@given(pose_pairs())
def test_compose_yaw_is_wrapped(ab: tuple[np.ndarray, np.ndarray]) -> None:
    a, b = ab
    assert_in_range(compose(a, b)[..., 2])
    assert_in_range(inverse(a)[..., 2])


def test_compose_known_answer() -> None:
    # Robot at (1, 2) facing +y; a point 3 m ahead and 1 m to its left is at (0, 5).
    a = np.array([1.0, 2.0, np.pi / 2])
    b = np.array([3.0, 1.0, np.pi / 2])
    assert_poses_close(compose(a, b), np.array([0.0, 5.0, np.pi]))
    assert_poses_close(inverse(a), np.array([-2.0, 1.0, -np.pi / 2]))
    assert_poses_close(relative(a, np.array([0.0, 5.0, np.pi])), b)


def test_compose_is_not_commutative() -> None:
    a = np.array([1.0, 0.0, np.pi / 2])
    b = np.array([1.0, 0.0, 0.0])
    assert not np.allclose(compose(a, b), compose(b, a))


def test_compose_does_not_edit_inputs() -> None:
    a = np.array([[1.0, 2.0, 3.0]])
    b = np.array([[4.0, 5.0, 6.0]])
    a0, b0 = a.copy(), b.copy()
    compose(a, b)
    inverse(a)
    relative(a, b)
    np.testing.assert_array_equal(a, a0)
    np.testing.assert_array_equal(b, b0)


@pytest.mark.numerics
@EXAMPLES
@given(pose_arrays(), pose_arrays(n=1))
def test_compose_broadcasts_single_pose(ps: np.ndarray, one: np.ndarray) -> None:
    q = one[0]  # (3,)
    want_left = np.stack([compose(q, p) for p in ps])
    want_right = np.stack([compose(p, q) for p in ps])
    got_left = compose(q, ps)
    got_right = compose(ps, q)
    assert got_left.shape == ps.shape
    assert got_right.shape == ps.shape
    # The loop takes the one-pose path: positions up to 1 km, so 2 ulps of cos times 1e3 m
    # (4.4e-13 m) plus the sum's rounding; 1e-11 m leaves a margin.
    assert_same_poses_to_rounding(got_left, want_left, atol_xy_m=1e-11)
    assert_same_poses_to_rounding(got_right, want_right, atol_xy_m=1e-11)
    assert_poses_close(relative(q, compose(q, ps)), ps)


def test_single_pose_shapes() -> None:
    p = np.array([1.0, 2.0, 0.3])
    assert compose(p, p).shape == (3,)
    assert inverse(p).shape == (3,)
    assert relative(p, p).shape == (3,)
    assert compose(np.zeros((2, 4, 3)), p).shape == (2, 4, 3)


# --- transform_points ------------------------------------------------------------------


@EXAMPLES
@given(
    pose_arrays(n=1),
    hnp.arrays(float, st.tuples(st.integers(0, 6), st.just(2)), elements=xy),
)
def test_transform_points_agrees_with_compose(one: np.ndarray, pts: np.ndarray) -> None:
    pose = one[0]
    got = transform_points(pose, pts)
    as_poses_ = np.concatenate([pts, np.zeros((len(pts), 1))], axis=1)
    want = compose(pose, as_poses_)[:, :2]
    assert got.shape == (len(pts), 2)
    np.testing.assert_allclose(got, want, rtol=0, atol=ATOL_XY_M)


@EXAMPLES
@given(pose_arrays(), hnp.arrays(float, st.tuples(st.integers(1, 5), st.just(2)), elements=xy))
def test_transform_points_broadcasts_over_poses(ps: np.ndarray, pts: np.ndarray) -> None:
    got = transform_points(ps, pts)
    assert got.shape == (len(ps), len(pts), 2)
    for i, p in enumerate(ps):
        np.testing.assert_allclose(got[i], transform_points(p, pts), rtol=0, atol=ATOL_XY_M)


def test_transform_points_known_answer() -> None:
    pose = [1.0, 2.0, np.pi / 2]
    got = transform_points(pose, [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    np.testing.assert_allclose(got, [[1.0, 3.0], [0.0, 2.0], [1.0, 2.0]], atol=1e-12)


def test_transform_points_inverse_round_trip() -> None:
    pose = np.array([3.0, -1.0, 2.5])
    pts = np.array([[1.0, 2.0], [-4.0, 0.5]])
    back = transform_points(inverse(pose), transform_points(pose, pts))
    np.testing.assert_allclose(back, pts, atol=1e-12)


# --- Pose2 -----------------------------------------------------------------------------


@EXAMPLES
@given(pose_pairs())
def test_pose2_matches_array_functions(ab: tuple[np.ndarray, np.ndarray]) -> None:
    a_arr, b_arr = ab[0][0], ab[1][0]
    a, b = Pose2.from_array(a_arr), Pose2.from_array(b_arr)
    assert_in_range(a.yaw)
    assert_poses_close(a.as_array(), a_arr)
    assert_poses_close((a @ b).as_array(), compose(a_arr, b_arr))
    assert_poses_close(a.inverse().as_array(), inverse(a_arr))
    assert_poses_close((a @ a.inverse()).as_array(), np.zeros(3))


def test_pose2_from_array_wraps_and_types() -> None:
    p = Pose2.from_array([1, 2, 3 * np.pi])
    assert p == Pose2(1.0, 2.0, np.pi)
    assert all(type(v) is float for v in (p.x, p.y, p.yaw))
    assert Pose2.from_array(np.array([[1.0, 2.0, 0.5]])) == Pose2(1.0, 2.0, 0.5)


def test_pose2_is_frozen() -> None:
    p = Pose2(1.0, 2.0, 0.0)
    with pytest.raises(AttributeError):
        p.x = 3.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "bad",
    [[1.0, 2.0], [np.nan, 0.0, 0.0], [0.0, 0.0, np.inf], [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]],
)
def test_pose2_from_array_rejects_bad_input(bad: list) -> None:
    with pytest.raises(ValueError):
        Pose2.from_array(bad)


# --- as_poses --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "good", [[0.0, 0.0, 0.0], [[1, 2, 3]], np.zeros((0, 3)), np.ones((2, 4, 3))]
)
def test_as_poses_accepts_valid(good: list) -> None:
    p = as_poses(good)
    assert p.dtype == np.float64
    assert p.shape == np.shape(good)


@pytest.mark.parametrize(
    "bad",
    [
        [np.nan, 0.0, 0.0],
        [[0.0, 0.0, 0.0], [0.0, np.nan, 0.0]],
        [0.0, 0.0, np.inf],
        [-np.inf, 0.0, 0.0],
    ],
)
def test_as_poses_rejects_non_finite(bad: list) -> None:
    with pytest.raises(ValueError, match="NaN or infinite"):
        as_poses(bad)


@pytest.mark.parametrize(
    "bad", [1.0, [], [1.0, 2.0], [1.0, 2.0, 3.0, 4.0], np.zeros((3, 2)), np.zeros((2, 3, 4))]
)
def test_as_poses_rejects_wrong_shape(bad: object) -> None:
    with pytest.raises(ValueError, match="last axis of size 3"):
        as_poses(bad)


@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False))
def test_wrap_scalar_matches_wrap_angle(a: float) -> None:
    w = wrap_scalar(a)
    assert -np.pi < w <= np.pi
    assert abs(float(wrap_angle(w - wrap_angle(a)))) < 1e-9


def test_segment_lengths_of_points_and_poses():
    np.testing.assert_allclose(segment_lengths([[0, 0], [3, 4], [3, 5]]), [5.0, 1.0])
    # Poses: the heading does not count.
    np.testing.assert_allclose(segment_lengths([[0, 0, 1.0], [1, 0, 2.0]]), [1.0])
    assert segment_lengths(np.zeros((1, 2))).shape == (0,)
    assert segment_lengths(np.zeros((0, 2))).shape == (0,)


@pytest.mark.numerics
def test_one_pose_path_is_the_array_path_within_rounding() -> None:
    # compose and inverse of single (3,) poses run on Python floats: the array path's
    # numbers to rounding (positions up to 50 m: 1e-12 m), for yaws in and far out of
    # range and at the wrap's edges.
    rng = np.random.default_rng(7)
    n = 5000
    a = np.column_stack([rng.uniform(-50, 50, (n, 2)), rng.uniform(-40, 40, n)])
    b = np.column_stack([rng.uniform(-50, 50, (n, 2)), rng.uniform(-40, 40, n)])
    edges = [np.pi, -np.pi, np.nextafter(-np.pi, 0), 2 * np.pi, -1e-300, 0.0, 3 * np.pi]
    a[: len(edges), 2] = edges
    b[: len(edges), 2] = 0.0
    got = np.stack([compose(p, q) for p, q in zip(a, b, strict=True)])
    assert_same_poses_to_rounding(got, compose(a, b), atol_xy_m=1e-12)
    got = np.stack([inverse(p) for p in a])
    assert_same_poses_to_rounding(got, inverse(a), atol_xy_m=1e-12)
