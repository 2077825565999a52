"""Weighted pose statistics and the clustering of particles by touching histogram bins."""

from __future__ import annotations

import itertools
import math

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from worlds.se2 import wrap_angle

_TWO_PI = 2.0 * math.pi


def weighted_pose_stats(
    poses: NDArray[np.float64], weights: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted mean (circular in yaw) and covariance of poses.

    Args:
        poses: ``(N, 3)`` poses ``(x, y, yaw)``, N >= 1.
        weights: ``(N,)`` non-negative weights with a positive sum (normalised here).

    Returns:
        ``(3,)`` mean and ``(3, 3)`` covariance, yaw residuals wrapped around the mean.
    """
    w = weights / weights.sum()
    yaw = math.atan2(float(w @ np.sin(poses[:, 2])), float(w @ np.cos(poses[:, 2])))
    mean = np.array([float(w @ poses[:, 0]), float(w @ poses[:, 1]), yaw])
    r = poses - mean
    r[:, 2] = wrap_angle(r[:, 2])
    cov = (r * w[:, None]).T @ r
    return mean, 0.5 * (cov + cov.T)


def particle_clusters(
    poses: NDArray[np.float64], bin_xy_m: float, bin_yaw_rad: float
) -> NDArray[np.intp]:
    """Cluster labels of poses whose histogram bins touch (26-neighbourhood, yaw wraps).

    Args:
        poses: ``(N, 3)`` poses ``(x, y, yaw)``, yaw in (-pi, pi].
        bin_xy_m: Bin side in x and y (m).
        bin_yaw_rad: Bin width in yaw (rad).

    Returns:
        ``(N,)`` labels ``0 .. C - 1``.
    """
    n_yaw = math.ceil(_TWO_PI / bin_yaw_rad)
    ix = np.floor(poses[:, 0] / bin_xy_m).astype(np.int64)
    iy = np.floor(poses[:, 1] / bin_xy_m).astype(np.int64)
    it = np.floor((poses[:, 2] + math.pi) / bin_yaw_rad).astype(np.int64) % n_yaw
    # One integer key per bin: x and y shifted to start at 1 (a one-bin margin keeps
    # neighbours' keys unique), yaw innermost.
    ix, iy = ix - ix.min() + 1, iy - iy.min() + 1
    ny = int(iy.max()) + 2

    def key(x: NDArray[np.int64], y: NDArray[np.int64], t: NDArray[np.int64]) -> NDArray:
        return (x * ny + y) * n_yaw + t

    keys, first, inverse = np.unique(key(ix, iy, it), return_index=True, return_inverse=True)
    bx, by, bt = ix[first], iy[first], it[first]
    rows, cols = [], []
    for dx, dy, dt in itertools.product((-1, 0, 1), repeat=3):
        if (dx, dy, dt) <= (0, 0, 0):  # each unordered neighbour pair once
            continue
        other = key(bx + dx, by + dy, (bt + dt) % n_yaw)
        pos = np.minimum(np.searchsorted(keys, other), len(keys) - 1)
        hit = keys[pos] == other
        rows.append(np.flatnonzero(hit))
        cols.append(pos[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    adjacency = coo_matrix((np.ones(len(r)), (r, c)), shape=(len(keys), len(keys)))
    _, bin_labels = connected_components(adjacency, directed=False)
    return bin_labels[inverse.reshape(-1)]
