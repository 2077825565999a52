"""Scan pairs for judging alignment: which pairs, their aligned poses, their misalignments.

The building blocks of the accuracy-vs-error evaluation of the CorAl papers
(``testbed.studies.coral``), as functions over poses, points and scans:

* :func:`pair_indices`: ``consecutive`` pairs (scan k and k + 1) or ``distant`` ones (scan
  k and the first later scan at least a distance away);
* :func:`refine_pose`: a point-to-point ICP that cleans a pair's "aligned" label, since
  SLAM-corrected log poses are off by a few centimetres now and then;
* :func:`shared_fraction`: whether two scans see the same structure at their poses;
* :func:`error_offsets`: sensor-frame offsets of given magnitudes in random directions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from worlds.lidar import Scan
from worlds.se2 import compose, transform_points

PAIR_KINDS = ("consecutive", "distant")
# The papers' range of translation errors (m).
ERRORS_M = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)
# Rows of the pairwise-distance table computed at once when finding distant pairs.
DISTANCE_BLOCK_ROWS = 512
# ICP that refines a pair's aligned pose: iteration cap, least correspondences, and the
# step below which it has converged.
ICP_ITERATIONS = 30
ICP_MIN_MATCHES = 10
ICP_DONE_M = 1e-4
ICP_DONE_RAD = 1e-5


def pair_indices(poses: NDArray[np.float64], kind: str, distant_min_m: float) -> NDArray[np.intp]:
    """``(P, 2)`` scan index pairs ``(k, j)``, ``j > k``, of one kind.

    ``consecutive``: ``j = k + 1``. ``distant``: ``j`` is the first later scan at least
    ``distant_min_m`` from scan ``k`` (scans with none are skipped).
    """
    n = len(poses)
    if kind == "consecutive":
        k = np.arange(n - 1)
        return np.stack([k, k + 1], axis=-1)
    xy = poses[:, :2]
    first = np.full(n, -1)
    # Blocks of rows keep the (rows, n) distance table small for logs of thousands of scans.
    for start in range(0, n, DISTANCE_BLOCK_ROWS):
        rows = np.arange(start, min(start + DISTANCE_BLOCK_ROWS, n))
        d = np.hypot(xy[None, :, 0] - xy[rows, None, 0], xy[None, :, 1] - xy[rows, None, 1])
        far = (d >= distant_min_m) & (np.arange(n)[None, :] > rows[:, None])
        first[rows] = np.where(far.any(axis=1), np.argmax(far, axis=1), -1)
    k = np.flatnonzero(first >= 0)
    return np.stack([k, first[k]], axis=-1)


def refine_pose(
    ref_world: NDArray[np.float64],
    src_local: NDArray[np.float64],
    pose0: NDArray[np.float64],
    gate_m: float,
    iterations: int = ICP_ITERATIONS,
) -> NDArray[np.float64]:
    """Point-to-point ICP: the source pose that best aligns its points to the reference.

    Args:
        ref_world: ``(Na, 2)`` reference points, world frame (m).
        src_local: ``(Nb, 2)`` source points in the source's sensor frame (m).
        pose0: ``(3,)`` initial world pose of the source.
        gate_m: Correspondences farther apart than this are ignored (m).
        iterations: Most ICP iterations.

    Returns:
        ``(3,)`` refined world pose of the source (``pose0`` if there are too few
        correspondences).
    """
    tree = cKDTree(ref_world)
    pose = np.asarray(pose0, dtype=float)
    for _ in range(iterations):
        src = transform_points(pose, src_local)
        d, i = tree.query(src, distance_upper_bound=gate_m)
        ok = np.isfinite(d)
        if np.count_nonzero(ok) < ICP_MIN_MATCHES:
            return pose
        p, q = src[ok], ref_world[i[ok]]
        pc, qc = p - p.mean(axis=0), q - q.mean(axis=0)
        # Closed-form 2D Kabsch: the rotation angle maximising sum q . R p.
        th = np.arctan2(np.sum(pc[:, 0] * qc[:, 1] - pc[:, 1] * qc[:, 0]), np.sum(pc * qc))
        c, s = np.cos(th), np.sin(th)
        t = q.mean(axis=0) - np.array([[c, -s], [s, c]]) @ p.mean(axis=0)
        step = np.array([t[0], t[1], th])
        pose = compose(step, pose)
        if np.hypot(t[0], t[1]) < ICP_DONE_M and abs(th) < ICP_DONE_RAD:
            break
    return pose


def shared_fraction(scan_a: Scan, scan_b: Scan, gate_m: float) -> float:
    """Fraction of both scans' world points within ``gate_m`` of the other scan's points."""
    a, b = scan_a.points_world(), scan_b.points_world()
    if len(a) == 0 or len(b) == 0:
        return 0.0
    d_ab, _ = cKDTree(b).query(a, distance_upper_bound=gate_m)
    d_ba, _ = cKDTree(a).query(b, distance_upper_bound=gate_m)
    return float((np.isfinite(d_ab).sum() + np.isfinite(d_ba).sum()) / (len(a) + len(b)))


def error_offsets(
    n_pairs: int, errors_m: Sequence[float], rng: np.random.Generator
) -> NDArray[np.float64]:
    """``(n_pairs, E, 3)`` sensor-frame offsets: magnitude ``errors_m[e]``, random heading."""
    heading = rng.uniform(0.0, 2.0 * np.pi, size=(n_pairs, len(errors_m)))
    e = np.asarray(errors_m, dtype=float)
    return np.stack([e * np.cos(heading), e * np.sin(heading), np.zeros_like(heading)], -1)
