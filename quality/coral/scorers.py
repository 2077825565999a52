"""Alignment scorers for the classifier: the protocol, CorAl's baselines and the registry.

A scorer turns two clouds placed in one common frame into a small feature vector for the
alignment classifier (``quality.coral.classifier``). Besides CorAl
(:class:`quality.coral.entropy.Coral`) there are the baselines it is compared with: the mean
point-to-point and point-to-line residuals within a gate, both ways
(:func:`point_to_point`, :func:`point_to_line`), and the D2D-NDT score
(:class:`NDTScore`). Scorers are looked up by name in :data:`SCORERS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from quality.coral.entropy import Coral, as_cloud


class Scorer(Protocol):
    """An alignment score as a feature vector for the classifier.

    ``features(a, b)`` takes two ``(N, 2)`` clouds in one frame and returns
    ``(len(feature_names),)`` floats, all NaN when the pair cannot be scored.
    """

    name: ClassVar[str]
    feature_names: ClassVar[tuple[str, ...]]

    def features(self, points_a: ArrayLike, points_b: ArrayLike) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class ResidualScore:
    """A residual baseline over both directions (each cloud's points against the other).

    Args:
        mean_m: Mean residual of the inlier points (m); NaN if none.
        inlier_fraction: Inlier points / all finite points of both clouds.
        valid: At least one inlier.
    """

    mean_m: float
    inlier_fraction: float
    valid: bool


def _residual_score(residuals: NDArray[np.float64], n_points: int) -> ResidualScore:
    """Pool ``(M,)`` residuals (NaN for outliers) of ``n_points`` query points."""
    inliers = residuals[np.isfinite(residuals)]
    if inliers.size == 0:
        return ResidualScore(np.nan, 0.0, False)
    return ResidualScore(float(inliers.mean()), inliers.size / max(n_points, 1), True)


def _finite(points: NDArray[np.float64]) -> NDArray[np.float64]:
    return points[np.all(np.isfinite(points), axis=1)]


def point_to_point(
    points_a: ArrayLike, points_b: ArrayLike, max_distance_m: float = 0.3
) -> ResidualScore:
    """Mean nearest-neighbour distance between two clouds, both ways, within a gate.

    Args:
        points_a: ``(Na, 2)`` cloud (m, common frame); NaN rows ignored.
        points_b: ``(Nb, 2)`` cloud (m, same frame).
        max_distance_m: Nearest neighbours farther than this are outliers (not counted).
    """
    a = _finite(as_cloud(points_a, "points_a"))
    b = _finite(as_cloud(points_b, "points_b"))
    if len(a) == 0 or len(b) == 0:
        return ResidualScore(np.nan, 0.0, False)
    d_ab, _ = cKDTree(b).query(a, distance_upper_bound=max_distance_m)
    d_ba, _ = cKDTree(a).query(b, distance_upper_bound=max_distance_m)
    return _residual_score(np.concatenate([d_ab, d_ba]), len(a) + len(b))


def _line_residuals(
    query: NDArray[np.float64], ref: NDArray[np.float64], k: int, max_distance_m: float
) -> NDArray[np.float64]:
    """``(M,)`` distance of each query point to the line fitted to its ``k`` nearest
    reference points within ``max_distance_m``; NaN with fewer than 3 such points.

    The line passes through the neighbours' mean along their principal direction (the
    eigenvector of the larger eigenvalue of their 2x2 covariance, in closed form).
    """
    dist, idx = cKDTree(ref).query(query, k=k, distance_upper_bound=max_distance_m)
    dist = dist.reshape(len(query), -1)
    idx = idx.reshape(len(query), -1)
    ok = np.isfinite(dist)  # (M, k); missing neighbours are padded with index len(ref)
    n = ok.sum(axis=1)
    nb = np.where(ok[..., None], np.concatenate([ref, np.zeros((1, 2))])[idx], 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = nb.sum(axis=1) / n[:, None]
        c = np.where(ok[..., None], nb - mean[:, None, :], 0.0)
        sxx = (c[..., 0] ** 2).sum(axis=1)
        sxy = (c[..., 0] * c[..., 1]).sum(axis=1)
        syy = (c[..., 1] ** 2).sum(axis=1)
    # Principal axis angle of a 2x2 covariance; the line's normal is perpendicular to it.
    phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    normal = np.stack([-np.sin(phi), np.cos(phi)], axis=-1)
    res = np.abs(np.einsum("md,md->m", query - mean, normal))
    return np.where(n >= 3, res, np.nan)


def point_to_line(
    points_a: ArrayLike, points_b: ArrayLike, max_distance_m: float = 0.3, neighbours: int = 5
) -> ResidualScore:
    """Mean point-to-line distance between two clouds, both ways, within a gate.

    Each point is compared with the line through its ``neighbours`` nearest points of
    the other cloud (at least 3 within ``max_distance_m``, else it is an outlier).

    Args:
        points_a: ``(Na, 2)`` cloud (m, common frame); NaN rows ignored.
        points_b: ``(Nb, 2)`` cloud (m, same frame).
        max_distance_m: Gate on the neighbours' distance (m).
        neighbours: Nearest neighbours the local line is fitted to.
    """
    a = _finite(as_cloud(points_a, "points_a"))
    b = _finite(as_cloud(points_b, "points_b"))
    if len(a) < 3 or len(b) < 3:
        return ResidualScore(np.nan, 0.0, False)
    res = np.concatenate(
        [
            _line_residuals(a, b, neighbours, max_distance_m),
            _line_residuals(b, a, neighbours, max_distance_m),
        ]
    )
    return _residual_score(res, len(a) + len(b))


@dataclass(frozen=True)
class PointToPoint:
    """Baseline features ``[mean NN residual, inlier fraction]`` (see :func:`point_to_point`)."""

    max_distance_m: float = 0.3

    name: ClassVar[str] = "p2p"
    feature_names: ClassVar[tuple[str, ...]] = ("mean_residual_m", "inlier_fraction")

    def features(self, points_a: ArrayLike, points_b: ArrayLike) -> NDArray[np.float64]:
        s = point_to_point(points_a, points_b, self.max_distance_m)
        return np.array([s.mean_m, s.inlier_fraction]) if s.valid else np.full(2, np.nan)


@dataclass(frozen=True)
class PointToLine:
    """Baseline features ``[mean point-to-line residual, inlier fraction]``
    (see :func:`point_to_line`)."""

    max_distance_m: float = 0.3
    neighbours: int = 5

    name: ClassVar[str] = "p2l"
    feature_names: ClassVar[tuple[str, ...]] = ("mean_residual_m", "inlier_fraction")

    def features(self, points_a: ArrayLike, points_b: ArrayLike) -> NDArray[np.float64]:
        s = point_to_line(points_a, points_b, self.max_distance_m, self.neighbours)
        return np.array([s.mean_m, s.inlier_fraction]) if s.valid else np.full(2, np.nan)


@dataclass(frozen=True)
class NDTScore:
    """Baseline feature ``[D2D-NDT score per source cell]`` at the given placement.

    The reference cloud's points become an NDT (one Gaussian per ``resolution_m`` cell,
    ``quality.alignability.ndt``), the source cloud's too; the score is the D2D-NDT objective's
    negated value (``sum d1 exp(-d2/2 m^T (C_i + C_j)^-1 m)`` over each source cell and
    its nearest reference cells, as perception_oru's ``NDTMatcherD2D``) divided by the
    number of source cells: large when the clouds' Gaussians coincide.

    Args:
        resolution_m: NDT cell size (m); the authors' NDT baselines used 0.4 to 0.6 m.
    """

    resolution_m: float = 0.5

    name: ClassVar[str] = "ndt"
    feature_names: ClassVar[tuple[str, ...]] = ("d2d_score_per_cell",)

    def features(self, points_a: ArrayLike, points_b: ArrayLike) -> NDArray[np.float64]:
        from quality.alignability.ndt import NDTConfig, d2d_objective, ndt_from_points, scan_cells

        a = _finite(as_cloud(points_a, "points_a"))
        b = _finite(as_cloud(points_b, "points_b"))
        config = NDTConfig(resolutions_m=(self.resolution_m,))
        if len(a) < config.min_points or len(b) < config.min_points:
            return np.full(1, np.nan)
        # The reference NDT covers the reference cloud with a cell of margin.
        corner = a.min(axis=0) - self.resolution_m
        fixed = ndt_from_points(
            a, self.resolution_m, config, corner, np.ptp(a, axis=0) + 2.0 * self.resolution_m
        )
        # The source is binned where it lies (identity pose in the common frame).
        cells = scan_cells(b[None], self.resolution_m, config)
        n_cells = int(cells.start[1])
        if n_cells == 0 or fixed.n_cells == 0:
            return np.full(1, np.nan)
        value, _, _ = d2d_objective(fixed, cells, 0, np.zeros(3), config)
        return np.array([-value / n_cells])


# Scorers by name: CorAl first, then the baselines it is compared with.
SCORERS: dict[str, type[Coral] | type[PointToPoint] | type[PointToLine] | type[NDTScore]] = {
    Coral.name: Coral,
    PointToPoint.name: PointToPoint,
    PointToLine.name: PointToLine,
    NDTScore.name: NDTScore,
}
