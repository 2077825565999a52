"""LidarSpec validation, beam angles, the noise model and Scan geometry."""

from __future__ import annotations

import numpy as np
import pytest

from worlds.errors import InputError
from worlds.lidar import FULL_CIRCLE_RAD, LidarSpec, Scan

# Enough samples that the std of a sample std is ~0.2 % and of a dropout rate ~0.15 %,
# so the 10 % and 1 % bounds below fail only on a real change in the noise model.
SAMPLES = 100_000

# --- LidarSpec validation --------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"beams": 0}, "beams"),
        ({"beams": -4}, "beams"),
        ({"fov_rad": 0.0}, "fov_rad"),
        ({"fov_rad": -1.0}, "fov_rad"),
        ({"fov_rad": FULL_CIRCLE_RAD + 1e-3}, "fov_rad"),
        ({"fov_rad": np.nan}, "fov_rad"),
        ({"max_range_m": 0.0}, "max_range_m"),
        ({"max_range_m": -5.0}, "max_range_m"),
        ({"max_range_m": np.nan}, "max_range_m"),
        ({"min_range_m": -0.1}, "min_range_m"),
        ({"min_range_m": 30.0, "max_range_m": 30.0}, "min_range_m"),
        ({"min_range_m": 40.0}, "min_range_m"),
        ({"min_range_m": np.nan}, "min_range_m"),
        ({"range_noise_std_m": -0.01}, "range_noise_std_m"),
        ({"range_noise_std_m": np.nan}, "range_noise_std_m"),
        ({"dropout_prob": -0.1}, "dropout_prob"),
        ({"dropout_prob": 1.5}, "dropout_prob"),
        ({"dropout_prob": np.nan}, "dropout_prob"),
    ],
)
def test_spec_validation_names_the_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(InputError) as info:
        LidarSpec(**kwargs)  # type: ignore[arg-type]
    assert info.value.field == f"lidar.{field}"
    assert f"field 'lidar.{field}'" in str(info.value)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"beams": 1},
        {"fov_rad": FULL_CIRCLE_RAD + 1e-10},  # rounding in a computed full circle
        {"fov_rad": 1e-3},
        {"min_range_m": 0.0},
        {"range_noise_std_m": 0.0},
        {"dropout_prob": 0.0},
        {"dropout_prob": 1.0},
        {"max_range_m": np.inf},
    ],
)
def test_spec_accepts_edge_values(kwargs: dict[str, float]) -> None:
    LidarSpec(**kwargs)  # type: ignore[arg-type]


# --- angles ----------------------------------------------------------------------------


@pytest.mark.parametrize("beams", [1, 2, 4, 360, 1081])
def test_full_circle_angles(beams: int) -> None:
    a = LidarSpec(beams=beams).angles()
    assert a.shape == (beams,)
    assert a[0] == -np.pi
    spacing = FULL_CIRCLE_RAD / beams
    np.testing.assert_allclose(np.diff(a), spacing, rtol=1e-12)
    # No duplicate endpoint: the beam after the last one is the first one again.
    assert a[-1] + spacing == pytest.approx(np.pi)
    assert a[-1] < np.pi - 0.5 * spacing


def test_full_circle_detected_with_rounding() -> None:
    spec = LidarSpec(beams=8, fov_rad=np.deg2rad(360.0))
    assert spec.full_circle
    assert not LidarSpec(beams=8, fov_rad=np.pi).full_circle


@pytest.mark.parametrize(("beams", "fov"), [(2, np.pi), (181, np.pi), (270, np.deg2rad(270.0))])
def test_partial_fov_angles(beams: int, fov: float) -> None:
    a = LidarSpec(beams=beams, fov_rad=fov).angles()
    assert a.shape == (beams,)
    assert a[0] == pytest.approx(-fov / 2, abs=1e-12)
    assert a[-1] == pytest.approx(fov / 2, abs=1e-12)
    np.testing.assert_allclose(a, -a[::-1], atol=1e-12)  # symmetric about the heading
    np.testing.assert_allclose(np.diff(a), fov / (beams - 1), rtol=1e-9)
    assert np.all(np.diff(a) > 0)  # right to left


def test_single_beam_partial_fov_looks_ahead() -> None:
    np.testing.assert_array_equal(LidarSpec(beams=1, fov_rad=1.0).angles(), [0.0])


# --- corrupt ---------------------------------------------------------------------------


def test_corrupt_is_deterministic_per_seed() -> None:
    spec = LidarSpec(beams=50, range_noise_std_m=0.05, dropout_prob=0.2)
    r = np.linspace(0.5, 11.0, 50)
    a = spec.corrupt(r, np.random.default_rng(7))
    b = spec.corrupt(r, np.random.default_rng(7))
    c = spec.corrupt(r, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)  # NaNs in the same places count as equal
    assert np.isnan(a).any()
    assert not np.array_equal(a, c, equal_nan=True)


def _corrupt_in_numpy(spec: LidarSpec, r: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The noise model written out in numpy (as it was before it was compiled)."""
    noisy = r + rng.normal(0.0, spec.range_noise_std_m, size=r.shape)
    noisy = np.where((noisy < spec.min_range_m) | (noisy > spec.max_range_m), np.inf, noisy)
    noisy = np.where(np.isfinite(r), noisy, np.inf)
    return np.where(rng.random(r.shape) < spec.dropout_prob, np.nan, noisy)


@pytest.mark.parametrize(
    "spec",
    [
        LidarSpec(),
        LidarSpec(min_range_m=0.5, max_range_m=3.0, range_noise_std_m=0.3, dropout_prob=0.3),
        LidarSpec(max_range_m=np.inf, range_noise_std_m=0.5),
    ],
)
@pytest.mark.parametrize("shape", [(60,), (7, 13), (0,)])
@pytest.mark.numerics
def test_corrupt_draws_and_values_are_the_numpy_models(spec, shape) -> None:
    """The same draws, the same no-returns and dropouts (discrete outcomes of the same
    numbers: exact) and the same noisy ranges to rounding: one addition of the same two
    numbers on both sides, equal today; relative 1e-12 (and 1e-12 m, for a range near a
    min_range_m of 0) bounds any rounding another build could give it."""
    r = np.random.default_rng(0).uniform(-1.0, 5.0, shape)
    r.flat[::3], r.flat[1::5], r.flat[2::7] = np.inf, np.nan, -np.inf
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    for ranges in (r, r.T if r.ndim == 2 else r[::-1]):  # also a non-contiguous input
        got, want = spec.corrupt(ranges, rng_a), _corrupt_in_numpy(spec, ranges, rng_b)
        assert got.shape == want.shape
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))  # dropouts
        np.testing.assert_array_equal(np.isposinf(got), np.isposinf(want))  # no-returns
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    assert rng_a.random() == rng_b.random()  # the streams were left in the same state


def test_unchecked_scan_keeps_its_arrays_and_equals_a_checked_one() -> None:
    ranges, angles, pose = np.array([1.0, np.inf, np.nan]), np.zeros(3), np.array([1.0, 2.0, 0.5])
    for a in (ranges, angles, pose):
        a.setflags(write=False)
    fast = Scan.unchecked(ranges, angles, pose, 0.3)
    checked = Scan(ranges, angles, pose_world=pose, stamp_s=0.3)
    assert fast.ranges_m is ranges and fast.angles_rad is angles and fast.pose_world is pose
    for name in ("ranges_m", "angles_rad", "pose_world"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(checked, name))
    assert fast.stamp_s == checked.stamp_s
    np.testing.assert_array_equal(fast.points_world(), checked.points_world())


def test_corrupt_does_not_edit_input_and_keeps_shape() -> None:
    spec = LidarSpec(beams=8, range_noise_std_m=0.1, dropout_prob=0.5)
    r = np.full((3, 8), 4.0)
    r[0, 0] = np.inf
    before = r.copy()
    out = spec.corrupt(r, np.random.default_rng(0))
    np.testing.assert_array_equal(r, before)
    assert out.shape == (3, 8)
    assert out.dtype == np.float64


def test_corrupt_keeps_inf() -> None:
    spec = LidarSpec(range_noise_std_m=0.5, dropout_prob=0.0)
    r = np.full(SAMPLES // 10, np.inf)
    out = spec.corrupt(r, np.random.default_rng(1))
    assert np.all(np.isposinf(out))


def test_corrupt_reads_any_non_finite_truth_as_no_return() -> None:
    # Only finite true ranges are hits; NaN or -inf truth must not leak out as a range or
    # as a "dropped" NaN when dropout is off.
    spec = LidarSpec(range_noise_std_m=0.1, dropout_prob=0.0, max_range_m=np.inf)
    out = spec.corrupt(np.array([np.nan, -np.inf, np.inf, 3.0]), np.random.default_rng(5))
    assert np.all(np.isposinf(out[:3]))
    assert np.isfinite(out[3])


def test_corrupt_noise_std_matches_spec() -> None:
    std = 0.05
    spec = LidarSpec(range_noise_std_m=std, dropout_prob=0.0)
    out = spec.corrupt(np.full(SAMPLES, 5.0), np.random.default_rng(2))
    assert np.all(np.isfinite(out))  # 5 m +- 20 sigma stays inside [min, max]
    assert abs(out.std() - std) < 0.1 * std
    assert abs(out.mean() - 5.0) < 5 * std / np.sqrt(SAMPLES)  # unbiased


def test_corrupt_without_noise_is_exact() -> None:
    spec = LidarSpec(range_noise_std_m=0.0)
    r = np.array([0.5, 3.25, 11.0])
    np.testing.assert_array_equal(spec.corrupt(r, np.random.default_rng(0)), r)


@pytest.mark.parametrize("p", [0.0, 0.05, 0.3, 0.9, 1.0])
def test_corrupt_dropout_fraction(p: float) -> None:
    spec = LidarSpec(range_noise_std_m=0.01, dropout_prob=p)
    r = np.full(SAMPLES, 5.0)
    r[::10] = np.inf  # dropped no-returns become NaN too
    out = spec.corrupt(r, np.random.default_rng(3))
    frac = np.isnan(out).mean()
    assert abs(frac - p) < 0.01
    kept = out[~np.isnan(out)]
    assert np.all(np.isposinf(kept) | ((kept > 4.5) & (kept < 5.5)))


def test_corrupt_out_of_range_becomes_inf() -> None:
    spec = LidarSpec(min_range_m=0.1, max_range_m=10.0, range_noise_std_m=0.0)
    r = np.array([0.0, 0.05, 0.1, 5.0, 10.0, 10.5, 1e9, np.inf])
    out = spec.corrupt(r, np.random.default_rng(0))
    np.testing.assert_array_equal(out, [np.inf, np.inf, 0.1, 5.0, 10.0, np.inf, np.inf, np.inf])


def test_corrupt_applies_range_limits_after_noise() -> None:
    # True range 10 m, max 10 m: about half the noisy readings overshoot and read inf.
    spec = LidarSpec(max_range_m=10.0, range_noise_std_m=0.1)
    out = spec.corrupt(np.full(SAMPLES // 10, 10.0), np.random.default_rng(4))
    assert abs(np.isinf(out).mean() - 0.5) < 0.03
    assert np.all(out[np.isfinite(out)] <= 10.0)


# --- Scan ------------------------------------------------------------------------------


def sample_scan(pose: object = None) -> Scan:
    ranges = np.array([1.0, np.inf, 2.0, np.nan, 3.0])
    angles = np.array([0.0, np.pi / 2, np.pi / 2, np.pi, np.pi])
    return Scan(ranges, angles, pose_world=pose)  # type: ignore[arg-type]


def test_scan_points_drop_invalid_beams() -> None:
    scan = sample_scan()
    assert scan.valid.tolist() == [True, False, True, False, True]
    np.testing.assert_allclose(scan.points(), [[1.0, 0.0], [0.0, 2.0], [-3.0, 0.0]], atol=1e-12)


def test_scan_points_general_angle() -> None:
    scan = Scan(np.array([2.0]), np.array([np.deg2rad(30.0)]))
    np.testing.assert_allclose(scan.points(), [[np.sqrt(3.0), 1.0]], atol=1e-12)


def test_scan_points_all_invalid() -> None:
    scan = Scan(np.array([np.inf, np.nan]), np.array([0.0, 1.0]), pose_world=np.zeros(3))
    assert scan.points().shape == (0, 2)
    assert scan.points_world().shape == (0, 2)


@pytest.mark.parametrize("pose", [[1.0, 2.0, np.pi / 2], np.array([[1.0, 2.0, np.pi / 2]])])
def test_scan_points_world(pose: object) -> None:
    scan = sample_scan(pose)
    assert scan.pose_world is not None
    assert scan.pose_world.shape == (3,)
    # Facing +y from (1, 2): sensor x maps to world +y, sensor y to world -x.
    np.testing.assert_allclose(
        scan.points_world(), [[1.0, 3.0], [-1.0, 2.0], [1.0, -1.0]], atol=1e-12
    )


def test_scan_points_world_needs_a_pose() -> None:
    with pytest.raises(InputError, match="no pose") as info:
        sample_scan().points_world()
    assert info.value.field == "scan.pose_world"
    assert "scan.pose_world" in str(info.value)


@pytest.mark.parametrize(
    ("ranges", "angles"),
    [
        (np.ones(3), np.ones(4)),
        (np.ones((2, 3)), np.ones((2, 3))),
        (np.ones(3), np.ones((1, 3))),
        (np.float64(1.0), np.float64(0.0)),
    ],
)
def test_scan_shape_mismatch(ranges: np.ndarray, angles: np.ndarray) -> None:
    with pytest.raises(InputError, match="1-D") as info:
        Scan(ranges, angles)
    assert info.value.field == "scan.ranges_m"
    assert "scan.ranges_m" in str(info.value)


@pytest.mark.parametrize("pose", [[1.0, 2.0], [np.nan, 0.0, 0.0], np.zeros((2, 3))])
def test_scan_rejects_bad_pose(pose: object) -> None:
    with pytest.raises(InputError) as info:
        sample_scan(pose)
    assert info.value.field == "scan.pose_world"


def test_scan_converts_lists_to_float_arrays() -> None:
    scan = Scan([1, 2], [0, 1])  # type: ignore[arg-type]
    assert scan.ranges_m.dtype == np.float64
    assert scan.angles_rad.dtype == np.float64


def test_corrupted_scan_end_to_end() -> None:
    spec = LidarSpec(beams=4, range_noise_std_m=0.0, dropout_prob=0.0, max_range_m=5.0)
    ranges = spec.corrupt(np.array([1.0, 2.0, 9.0, 4.0]), np.random.default_rng(0))
    scan = Scan(ranges, spec.angles(), pose_world=np.array([0.0, 0.0, 0.0]))
    # Angles -pi, -pi/2, 0, pi/2; the 9 m beam is beyond max range.
    np.testing.assert_allclose(
        scan.points_world(), [[-1.0, 0.0], [0.0, -2.0], [0.0, 4.0]], atol=1e-12
    )
