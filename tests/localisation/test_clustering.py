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
