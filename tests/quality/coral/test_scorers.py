"""The residual and NDT baselines on synthetic clouds, and the registry of scorers."""

import numpy as np

from quality.coral.entropy import Coral
from quality.coral.scorers import (
    SCORERS,
    NDTScore,
    PointToLine,
    PointToPoint,
    point_to_line,
    point_to_point,
)


def test_residual_baselines_zero_when_identical_and_grow_with_offset(room_cloud):
    rng = np.random.default_rng(8)
    a, b = room_cloud(rng), room_cloud(rng)
    assert point_to_point(a, a).mean_m == 0.0
    assert point_to_line(a, a).mean_m < 0.005  # below the clouds' noise std
    direction = np.array([np.cos(0.4), np.sin(0.4)])
    for score in (point_to_point, point_to_line):
        means = [score(a, b + d * direction).mean_m for d in (0.0, 0.05, 0.1, 0.2)]
        assert np.all(np.diff(means) > 0.0), (score.__name__, means)


def test_point_to_line_ignores_a_slide_along_a_wall():
    x = np.arange(0.0, 5.0, 0.03)
    wall = np.column_stack([x, np.zeros_like(x)])
    slid = wall + np.array([0.1, 0.0])
    assert point_to_line(wall, slid).mean_m < 1e-9
    assert point_to_point(wall, slid).mean_m > 0.0


def test_ndt_score_falls_with_offset(room_cloud):
    rng = np.random.default_rng(10)
    a, b = room_cloud(rng), room_cloud(rng)
    direction = np.array([np.cos(0.4), np.sin(0.4)])
    scores = [NDTScore().features(a, b + d * direction)[0] for d in (0.0, 0.1, 0.2, 0.4)]
    assert np.all(np.diff(scores) < 0.0), scores
    assert np.isnan(NDTScore().features(a[:2], b)[0])


def test_scorers_registry_and_features(room_cloud):
    rng = np.random.default_rng(9)
    a, b = room_cloud(rng), room_cloud(rng)
    assert list(SCORERS) == ["coral", "p2p", "p2l", "ndt"]
    for scorer in (Coral(), PointToPoint(), PointToLine(), NDTScore()):
        f = scorer.features(a, b)
        assert f.shape == (len(scorer.feature_names),)
        assert np.all(np.isfinite(f))
        assert SCORERS[scorer.name] is type(scorer)
