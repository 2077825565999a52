"""Weighted pose statistics and the clustering of particles by touching histogram bins."""

from __future__ import annotations

import itertools
import math

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from testbed.localisation.weights import pairwise_sum
from testbed.sim.motion import wrap_compiled

_TWO_PI = 2.0 * math.pi


def weighted_pose_stats(
    poses: NDArray[np.float64],
    weights: NDArray[np.float64],
    cos_yaw: NDArray[np.float64] | None = None,
    sin_yaw: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted mean (circular in yaw) and covariance of poses.

    The elementwise work runs in compiled passes, the dot products in numpy (BLAS: their
    order of summation is the library's), so the numbers are those of the plain numpy
    expressions bit for bit.

    Args:
        poses: ``(N, 3)`` poses ``(x, y, yaw)``, N >= 1, C-contiguous.
        weights: ``(N,)`` non-negative weights with a positive sum (normalised here).
        cos_yaw: ``(N,)`` contiguous ``cos`` of the yaws, when the caller has them (the
            sensor kernel computes them); computed here otherwise.
        sin_yaw: ``(N,)`` contiguous ``sin`` of the yaws, with ``cos_yaw``.

    Returns:
        ``(3,)`` mean and ``(3, 3)`` covariance, yaw residuals wrapped around the mean.
    """
    w = _normalised(weights)
    if cos_yaw is None or sin_yaw is None:
        cos_yaw, sin_yaw = _cos_sin(poses)
    yaw = math.atan2(float(w @ sin_yaw), float(w @ cos_yaw))
    mean = np.array([float(w @ poses[:, 0]), float(w @ poses[:, 1]), yaw])
    r, r_weighted = _residuals(poses, mean, w)
    cov = r_weighted.T @ r
    return mean, 0.5 * (cov + cov.T)


@numba.njit(cache=True)
def _normalised(weights):
    """``weights / weights.sum()`` (numpy's pairwise sum)."""
    total = pairwise_sum(weights, 0, weights.shape[0])
    return weights / total


@numba.njit(cache=True)
def _cos_sin(poses):
    """``np.cos`` and ``np.sin`` of the yaws (the C library's, as numpy's are)."""
    n = poses.shape[0]
    cos_yaw = np.empty(n)
    sin_yaw = np.empty(n)
    for i in range(n):
        cos_yaw[i] = math.cos(poses[i, 2])
        sin_yaw[i] = math.sin(poses[i, 2])
    return cos_yaw, sin_yaw


@numba.njit(cache=True)
def _residuals(poses, mean, w):
    """``r = poses - mean`` with the yaw residual wrapped, and ``r * w[:, None]``."""
    n = poses.shape[0]
    r = np.empty((n, 3))
    r_weighted = np.empty((n, 3))
    for i in range(n):
        r[i, 0] = poses[i, 0] - mean[0]
        r[i, 1] = poses[i, 1] - mean[1]
        r[i, 2] = wrap_compiled(poses[i, 2] - mean[2])
        for k in range(3):
            r_weighted[i, k] = r[i, k] * w[i]
    return r, r_weighted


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
