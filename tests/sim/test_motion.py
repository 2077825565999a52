"""The odometry motion model: increments, their decomposition, vectorised sampling."""

import math

import numpy as np
import pytest

from testbed.sim.motion import (
    MIN_CHORD_FOR_HEADING_M,
    OdometryNoise,
    apply_increment,
    arc_increment,
    odometry_increment,
    sample_odometry_motion,
    wrap_compiled,
)
from worlds.se2 import wrap_angle

# (v, w) commands over 0.5 s: straight, arcs both ways, reversing, reversing on an arc.
COMMANDS = [(0.5, 0.0), (0.4, 0.8), (0.3, -1.2), (-0.4, 0.0), (-0.3, 0.9), (1.0, 3.0)]
START = (1.0, -2.0, 3.0)


@pytest.mark.parametrize(("v", "w"), COMMANDS)
def test_decomposition_inverts_apply_increment(v, w):
    inc = arc_increment(v, w, 0.5)
    end = apply_increment(START, *inc)
    rot1, trans, rot2 = odometry_increment(START, end)
    np.testing.assert_allclose(apply_increment(START, rot1, trans, rot2), end, atol=1e-12)
    assert trans == pytest.approx(inc[1], abs=1e-12)
    assert math.remainder(rot1 - inc[0], 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    assert math.remainder(rot2 - inc[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_reverse_motion_turns_to_the_chord_behind():
    rot1, trans, rot2 = odometry_increment((0.0, 0.0, 0.0), (-0.3, 0.0, 0.0))
    assert abs(rot1) == pytest.approx(math.pi)
    assert trans == pytest.approx(0.3)
    assert math.remainder(rot1 + rot2, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_tiny_chord_puts_the_whole_turn_in_rot2():
    rot1, trans, rot2 = odometry_increment(
        (0.0, 0.0, 0.0), (0.0, 0.5 * MIN_CHORD_FOR_HEADING_M, 0.3)
    )
    assert rot1 == 0.0
    assert rot2 == pytest.approx(0.3)
    assert trans == pytest.approx(0.5 * MIN_CHORD_FOR_HEADING_M)


@pytest.mark.parametrize(("v", "w"), COMMANDS)
def test_zero_noise_moves_every_particle_by_the_increment(v, w):
    rng = np.random.default_rng(0)
    particles = np.column_stack(
        [rng.uniform(-5, 5, 50), rng.uniform(-5, 5, 50), rng.uniform(-np.pi, np.pi, 50)]
    )
    before = particles.copy()
    inc = arc_increment(v, w, 0.5)
    moved = sample_odometry_motion(particles, inc, OdometryNoise.zero(), rng)
    expected = np.array([apply_increment(tuple(q), *inc) for q in particles])
    np.testing.assert_allclose(moved, expected, atol=1e-12)
    np.testing.assert_array_equal(particles, before)  # input untouched


@pytest.mark.parametrize("increment", [(0.3, 0.5, -0.2), (math.pi - 0.1, 0.4, 0.2)])
def test_sample_statistics_match_the_noise_model(increment):
    # The second increment reverses: the smaller turn (0.1 rad) drives the noise.
    # trans stays > 4 sigma from 0, so no sample flips into reverse and the increment
    # recovered from the end pose is the noisy one that was applied.
    noise = OdometryNoise(0.1, 0.05, 0.05, 0.02)
    rng = np.random.default_rng(1)
    n = 20_000
    moved = sample_odometry_motion(np.zeros((n, 3)), increment, noise, rng)
    # Recover each particle's noisy increment and compare its spread with stds().
    incs = np.array([odometry_increment((0.0, 0.0, 0.0), q) for q in moved])
    residual = incs - np.array(increment)
    residual[:, [0, 2]] = np.remainder(residual[:, [0, 2]] + np.pi, 2 * np.pi) - np.pi
    expected = np.array(noise.stds(*increment))
    np.testing.assert_allclose(residual.std(axis=0), expected, rtol=0.1)
    np.testing.assert_allclose(residual.mean(axis=0), 0.0, atol=0.1 * expected.max())


def test_same_generator_seed_same_samples():
    inc = (0.2, 0.4, 0.1)
    a = sample_odometry_motion(np.zeros((10, 3)), inc, OdometryNoise(), np.random.default_rng(5))
    b = sample_odometry_motion(np.zeros((10, 3)), inc, OdometryNoise(), np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)


# Wrapped angles (rad) can lie near 0, where ulps mean nothing: the wrap's own rounding
# is absolute, an ulp or two of the angle wrapped (pi - a is rounded at a's scale). The
# headings below stay under 16 rad (ulp 3.6e-15): 1e-14. A result on the wrong side of
# +-pi would be 2 pi off.
ANGLE_ATOL = 1e-14


@pytest.mark.numerics
def test_compiled_wrap_is_wrap_angle_within_rounding() -> None:
    rng = np.random.default_rng(0)
    edges = [math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 2 * math.pi, -1e-300, 1e6]
    a = np.concatenate([rng.uniform(-30.0, 30.0, 20000), rng.normal(math.pi, 1e-12, 2000), edges])
    got, want = np.array([wrap_compiled(v) for v in a]), wrap_angle(a)
    # Four ulps of each angle (and of 2 pi, for those below it).
    bound = 4.0 * np.spacing(np.abs(a) + 2.0 * math.pi)
    assert np.all(np.abs(got - want) <= bound), np.max(np.abs(got - want) / bound)
    assert np.all((got > -math.pi) & (got <= math.pi))
    assert got[-7:-5].tolist() == [math.pi, math.pi]  # -pi wraps to pi, exactly


@pytest.mark.numerics
def test_compiled_motion_is_the_numpy_expressions_within_rounding() -> None:
    """The compiled pass calls the C library's cos and sin, numpy its own (SIMD kernels on
    AVX-512): each within 1 ulp of the exact value, so 2 ulps (4.4e-16) apart at most,
    times a translation of a few metres. Positions (m; near 0 where q and t cos cancel)
    within relative 1e-12, absolute 1e-12; yaws (the same additions and wrap) within
    ANGLE_ATOL."""
    rng = np.random.default_rng(2)
    n = 50_000
    q = np.column_stack([rng.uniform(-50, 50, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    noise = OdometryNoise(0.3, 0.2, 0.3, 0.2)
    for increment in [(0.3, 0.5, -0.2), (math.pi - 0.1, 2.0, 3.0), (-3.0, 0.01, -3.1)]:
        got = sample_odometry_motion(q, increment, noise, np.random.default_rng(9))
        e = np.random.default_rng(9).standard_normal((n, 3))
        s1, st, s2 = noise.stds(*increment)
        heading = q[:, 2] + (increment[0] - s1 * e[:, 0])
        t = increment[1] - st * e[:, 1]
        close = {"rtol": 1e-12, "atol": 1e-12}
        np.testing.assert_allclose(got[:, 0], q[:, 0] + t * np.cos(heading), **close)
        np.testing.assert_allclose(got[:, 1], q[:, 1] + t * np.sin(heading), **close)
        yaw = wrap_angle(heading + (increment[2] - s2 * e[:, 2]))
        np.testing.assert_allclose(got[:, 2], yaw, rtol=1e-12, atol=ANGLE_ATOL)
