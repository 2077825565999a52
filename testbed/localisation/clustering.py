"""Weighted pose statistics and the clustering of particles by touching histogram bins."""

from __future__ import annotations

import itertools
import math

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from testbed.localisation.resampling import exact_inverse, pose_bins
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
    # ndarray.dot runs the same BLAS dot as @ (numpy's DOUBLE_dot), with less call overhead.
    yaw = math.atan2(float(w.dot(sin_yaw)), float(w.dot(cos_yaw)))
    mean = np.array([float(w.dot(poses[:, 0])), float(w.dot(poses[:, 1])), yaw])
    r, r_weighted = _residuals(poses, mean, w)
    cov = r_weighted.T @ r
    return mean, _symmetrised(cov)


@numba.njit(cache=True)
def _symmetrised(cov):
    """``0.5 * (cov + cov.T)``, without numpy's per-call cost on a 3 x 3."""
    out = np.empty_like(cov)
    for i in range(cov.shape[0]):
        for j in range(cov.shape[1]):
            out[i, j] = 0.5 * (cov[i, j] + cov[j, i])
    return out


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


# The compiled clustering labels bins in a dense array over the cloud's bounding box of
# bins when it has at most this many (16 MB of int32; global localisation over a 40 x 34 m
# map at 0.5 m x 10 deg has 196k); larger boxes take particle_clusters' sparse graph.
_DENSE_CLUSTER_BINS_LIMIT = 2**22


def heaviest_cluster(
    poses: NDArray[np.float64], weights: NDArray[np.float64], bin_xy_m: float, bin_yaw_rad: float
) -> NDArray[np.bool_]:
    """Which poses belong to the cluster of :func:`particle_clusters` with the largest total
    weight: ``labels == argmax(bincount(labels, weights))``, the same mask (the same sums,
    in particle order, and ties to the cluster whose first bin comes first, as the labels
    are numbered), in one compiled pass over the bins.

    Args:
        poses: ``(N, 3)`` poses ``(x, y, yaw)``, yaw in (-pi, pi], N >= 1.
        weights: ``(N,)`` weights.
        bin_xy_m: Bin side in x and y (m).
        bin_yaw_rad: Bin width in yaw (rad).

    Returns:
        ``(N,)`` mask of the heaviest cluster's poses.
    """
    n_yaw = math.ceil(_TWO_PI / bin_yaw_rad)
    keep = _dense_heaviest_cluster(
        np.ascontiguousarray(poses),
        np.ascontiguousarray(weights, dtype=float),
        bin_xy_m,
        exact_inverse(bin_xy_m),
        bin_yaw_rad,
        n_yaw,
        _DENSE_CLUSTER_BINS_LIMIT,
    )
    if len(keep) == len(poses):
        return keep
    labels = particle_clusters(poses, bin_xy_m, bin_yaw_rad)
    return labels == np.argmax(np.bincount(labels, weights=weights))


@numba.njit(cache=True)
def _dense_heaviest_cluster(poses, weights, bin_xy_m, inverse_xy, bin_yaw_rad, n_yaw, dense_limit):
    """:func:`heaviest_cluster` over a dense array of bins; empty if it would exceed
    ``dense_limit`` bins. Clusters are flooded from each particle's bin in particle order;
    each keeps its smallest bin index, which orders them as ``particle_clusters`` numbers
    them (its keys sort bins by x, then y, then yaw, as this index does)."""
    n = poses.shape[0]
    bx, by, bt = pose_bins(poses, bin_xy_m, inverse_xy, bin_yaw_rad, math.pi)
    bt %= n_yaw
    x0, y0 = bx.min(), by.min()
    nx, ny = bx.max() - x0 + 1, by.max() - y0 + 1
    if float(nx) * float(ny) * float(n_yaw) > dense_limit:
        return np.zeros(0, np.bool_)
    # -2: no particle; -1: occupied, not yet flooded; else the bin's cluster.
    cluster_of = np.full(nx * ny * n_yaw, -2, np.int32)
    cell = np.empty(n, np.int64)
    for i in range(n):
        cell[i] = ((bx[i] - x0) * ny + (by[i] - y0)) * n_yaw + bt[i]
        cluster_of[cell[i]] = -1
    first_bin = np.empty(n, np.int64)
    stack = np.empty(n, np.int64)  # each occupied bin is pushed once: at most n
    clusters = 0
    for i in range(n):
        if cluster_of[cell[i]] != -1:
            continue
        cluster_of[cell[i]] = clusters
        first_bin[clusters] = cell[i]
        stack[0] = cell[i]
        top = 1
        while top > 0:
            top -= 1
            c = stack[top]
            first_bin[clusters] = min(first_bin[clusters], c)
            t = c % n_yaw
            y = (c // n_yaw) % ny
            x = c // (n_yaw * ny)
            for dx in range(-1, 2):
                for dy in range(-1, 2):
                    if not (0 <= x + dx < nx and 0 <= y + dy < ny):
                        continue
                    for dt in range(-1, 2):
                        other = ((x + dx) * ny + (y + dy)) * n_yaw + (t + dt) % n_yaw
                        if cluster_of[other] == -1:
                            cluster_of[other] = clusters
                            stack[top] = other
                            top += 1
        clusters += 1
    total = np.zeros(clusters)
    for i in range(n):  # bincount's sums: particle by particle
        total[cluster_of[cell[i]]] += weights[i]
    best = 0  # np.argmax in the labels' order: the first largest sum, or the first nan
    for k in range(1, clusters):
        if math.isnan(total[best]):
            heavier = math.isnan(total[k]) and first_bin[k] < first_bin[best]
        elif math.isnan(total[k]):
            heavier = True
        else:
            heavier = total[k] > total[best] or (
                total[k] == total[best] and first_bin[k] < first_bin[best]
            )
        if heavier:
            best = k
    keep = np.empty(n, np.bool_)
    for i in range(n):
        keep[i] = cluster_of[cell[i]] == best
    return keep
