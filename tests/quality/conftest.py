"""Fixtures of the quality tests: a synthetic room scanned as a 2D point cloud."""

import numpy as np
import pytest

# A room with a pillar: wall segments (x0, y0, x1, y1) in metres.
SEGMENTS = np.array(
    [
        [0.0, 0.0, 6.0, 0.0],
        [6.0, 0.0, 6.0, 4.0],
        [6.0, 4.0, 0.0, 4.0],
        [0.0, 4.0, 0.0, 0.0],
        [2.0, 1.5, 3.0, 1.5],
        [3.0, 1.5, 3.0, 2.5],
        [3.0, 2.5, 2.0, 2.5],
        [2.0, 2.5, 2.0, 1.5],
    ]
)


def _room_cloud(rng, spacing_m=0.04, noise_m=0.005):
    """Points every ``spacing_m`` along the room's walls (random phase), Gaussian noise."""
    parts = []
    for x0, y0, x1, y1 in SEGMENTS:
        length = np.hypot(x1 - x0, y1 - y0)
        t = (rng.uniform(0, spacing_m) + np.arange(0.0, length, spacing_m)) / length
        t = t[t <= 1.0]
        parts.append(np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)]))
    pts = np.concatenate(parts)
    return pts + rng.normal(0.0, noise_m, pts.shape)


@pytest.fixture(scope="session")
def room_cloud():
    """``room_cloud(rng, spacing_m=0.04, noise_m=0.005)``: the room's walls as noisy points."""
    return _room_cloud
