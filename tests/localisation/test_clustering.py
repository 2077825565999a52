"""Particle clusters by touching KLD bins, and weighted pose statistics."""

import math

import numpy as np
import pytest

from testbed.localisation.clustering import particle_clusters, weighted_pose_stats
from worlds.se2 import wrap_angle


def test_clusters_join_touching_bins_and_wrap_in_yaw():
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.normal(2.0, 0.1, 50), rng.normal(2.0, 0.1, 50), np.zeros(50)])
    # A blob straddling yaw = +-pi is one cluster, not two.
    yaw = wrap_angle(math.pi + rng.normal(0.0, 0.05, 50))
    b = np.column_stack([rng.normal(8.0, 0.1, 50), rng.normal(5.0, 0.1, 50), yaw])
    labels = particle_clusters(np.vstack([a, b]), 0.5, math.radians(10.0))
    assert len(set(labels[:50])) == 1 and len(set(labels[50:])) == 1
    assert labels[0] != labels[50]


def test_weighted_stats_know_the_answer_across_pi():
    poses = np.array([[0.0, 0.0, math.pi - 0.1], [2.0, 0.0, -math.pi + 0.1]])
    mean, cov = weighted_pose_stats(poses, np.array([1.0, 3.0]))
    assert mean[0] == pytest.approx(1.5) and abs(abs(mean[2]) - math.pi) < 0.06
    assert cov[0, 0] == pytest.approx(0.75)  # 0.25 * 1.5^2 + 0.75 * 0.5^2


def _clouds(rng):
    """Clouds to cluster: tight and spread blobs, one straddling yaw = +-pi, equal weights
    (ties between equal clusters), a single pose."""
    for _ in range(40):
        blobs = []
        for _ in range(rng.integers(1, 5)):
            k = int(rng.integers(1, 80))
            centre = rng.uniform([-5.0, -5.0, -math.pi], [5.0, 5.0, math.pi])
            spread = rng.uniform(0.05, 1.0)
            blob = centre + rng.normal(0.0, [spread, spread, spread / 2], (k, 3))
            blobs.append(blob)
        poses = np.vstack(blobs)
        poses[:, 2] = wrap_angle(poses[:, 2])
        yield poses, rng.gamma(0.5, size=len(poses))
        yield poses, np.ones(len(poses))
    twins = np.array([[0.0, 0.0, 3.1], [0.1, 0.0, -3.1], [5.0, 5.0, 0.0], [5.1, 5.0, 0.0]])
    yield twins, np.ones(4)  # two clusters of equal weight: the first one's bin wins
    yield np.array([[1.0, 2.0, 0.5]]), np.ones(1)


@pytest.mark.numerics
@pytest.mark.parametrize("dense", [True, False])
def test_heaviest_cluster_is_the_labels_argmax(monkeypatch, dense):
    # A discrete outcome (a mask) of the same inputs through integer bins and sums of
    # weights in the same order: exact on every CPU, so compared exactly.
    from testbed.localisation import clustering

    if not dense:  # every cloud takes the sparse graph
        monkeypatch.setattr(clustering, "_DENSE_CLUSTER_BINS_LIMIT", 0)
    for poses, w in _clouds(np.random.default_rng(1)):
        labels = particle_clusters(poses, 0.5, math.radians(10.0))
        want = labels == np.argmax(np.bincount(labels, weights=w))
        got = clustering.heaviest_cluster(poses, w, 0.5, math.radians(10.0))
        np.testing.assert_array_equal(got, want)


@pytest.mark.numerics
def test_weighted_stats_are_the_numpy_expressions_within_rounding():
    """Compiled passes around the same BLAS calls: the plain numpy expressions' numbers
    to rounding, with the yaws' cos and sin computed here or handed in.

    Computed in the compiled pass they come from libm, here from numpy (SIMD kernels on
    AVX-512, 1-2 ulps apart), and move the circular mean's atan2 and the yaw residuals by
    a few ulps. Means (m, rad; a yaw or a one-pose mean may lie near 0): relative 1e-12,
    absolute 1e-12. Covariances: relative 1e-12 of their largest entry (off-diagonal
    terms can be near 0), with an absolute floor of 1e-24, the mean's floor squared."""
    rng = np.random.default_rng(5)
    for n in (1, 7, 130, 2000):
        poses = np.column_stack([rng.normal(3.0, 2.0, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
        weights = rng.gamma(0.5, size=n)
        w = weights / weights.sum()
        yaw = math.atan2(float(w @ np.sin(poses[:, 2])), float(w @ np.cos(poses[:, 2])))
        mean = np.array([float(w @ poses[:, 0]), float(w @ poses[:, 1]), yaw])
        r = poses - mean
        r[:, 2] = wrap_angle(r[:, 2])
        cov = (r * w[:, None]).T @ r
        for trig in ((), (np.cos(poses[:, 2]), np.sin(poses[:, 2]))):
            got_mean, got_cov = weighted_pose_stats(poses, weights, *trig)
            np.testing.assert_allclose(got_mean, mean, rtol=1e-12, atol=1e-12)
            want_cov = 0.5 * (cov + cov.T)
            scale = float(np.abs(want_cov).max())
            # (A one-pose covariance is ~0: 1e-24, the mean's floor squared, bounds it.)
            np.testing.assert_allclose(got_cov, want_cov, rtol=1e-12, atol=1e-12 * scale + 1e-24)
