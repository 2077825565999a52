"""CorAl cost for one pair of 720-point scans: batched moments against a per-point loop.

Same two scans, one process. The reference is the formula point by point: a KD-tree
ball query per point, the neighbourhood's covariance, its entropy. The classifier's
features (CorAl at two radii from one neighbour pass, plus the median) and the baselines
are shown too. Run with ``make bench``.
"""

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.spatial import cKDTree
from timing import best_seconds

from quality.coral.entropy import ENTROPY_CONST_2D, Coral, coral
from quality.coral.scorers import point_to_line, point_to_point
from testbed.studies.coral import SimScans, simulate_scans
from worlds import LidarSpec
from worlds.catalog import resolve_world

WORLD = "warehouse"
BEAMS = 720
RADIUS_M = 0.3
MIN_POINTS = 5
NOISE_STD_M = 0.02
REPEATS = 20


def per_point_loop(a, b):
    """The CorAl formula one query point at a time (the textbook reading of the method)."""
    union = np.concatenate([a, b])
    label = np.r_[np.zeros(len(a)), np.ones(len(b))]
    tree = cKDTree(union)
    joint, sep = [], []
    for q in range(len(union)):
        near = np.asarray(tree.query_ball_point(union[q], RADIUS_M))
        own = near[label[near] == label[q]]
        if len(near) == len(own) or len(own) < MIN_POINTS:
            continue
        h = []
        for idx in (near, own):
            cov = np.cov(union[idx].T, bias=True) + NOISE_STD_M**2 * np.eye(2)
            h.append(ENTROPY_CONST_2D + 0.5 * np.log(np.linalg.det(cov)))
        joint.append(h[0])
        sep.append(h[1])
    return float(np.mean(joint)), float(np.mean(sep))


def main():
    spec = LidarSpec(beams=BEAMS, max_range_m=12.0, range_noise_std_m=0.02)
    scans = simulate_scans(
        resolve_world(WORLD), SimScans(lidar=spec, spacing_m=0.3), np.random.default_rng(0)
    )
    valid = np.array([s.valid.sum() for s in scans.scans])
    k = int(np.argmax(valid[:-1] + valid[1:]))  # the consecutive pair with the most returns
    a = scans.scans[k].points_world()
    b = scans.scans[k + 1].points_world() + np.array([0.1, 0.05])  # a misaligned pair
    fast = coral(a, b, radius_m=RADIUS_M, min_points=MIN_POINTS, noise_std_m=NOISE_STD_M)
    np.testing.assert_allclose(per_point_loop(a, b), (fast.joint, fast.separate), rtol=1e-9)

    rows = [
        ("per-point Python loop", best_seconds(lambda: per_point_loop(a, b), 2)),
        (
            "coral() compiled cell pass",
            best_seconds(lambda: coral(a, b, RADIUS_M, MIN_POINTS), REPEATS),
        ),
        (
            f"Coral().features ({Coral.radius_m} + {Coral.wide_radius_m} m)",
            best_seconds(lambda: Coral().features(a, b), REPEATS),
        ),
        ("point_to_point baseline", best_seconds(lambda: point_to_point(a, b), REPEATS)),
        ("point_to_line baseline", best_seconds(lambda: point_to_line(a, b), REPEATS)),
    ]
    baseline = rows[0][1]
    table = Table(title=f"CorAl, one pair of {len(a)} + {len(b)} points, r = {RADIUS_M} m, {WORLD}")
    for col in ("method", "ms / pair", "speed-up vs loop"):
        table.add_column(col, justify="left" if col == "method" else "right")
    for name, seconds in rows:
        table.add_row(name, f"{seconds * 1e3:.2f}", f"{baseline / seconds:.0f}x")
    Console(width=120).print(table)


if __name__ == "__main__":
    main()
