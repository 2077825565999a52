"""CorAl: are two 2D point clouds correctly aligned? Differential entropy.

CorAl (Adolfsson et al., ECMR 2021 / RAS 2022; see ``shared/research/coral.md``) fits a
Gaussian to the neighbourhood of every point twice: within its own cloud (the *separate*
entropy) and within the union of both clouds (the *joint* entropy). Aligned clouds see the
same surfaces, so joint ~ separate; a misalignment smears the surfaces and joint > separate.
The separate entropy is the scene's own baseline, which is why the score transfers across
environments better than a raw residual.

All functions take clouds already placed in one common frame (usually the world frame:
``Scan.points()`` composed with each scan's pose). The neighbourhood statistics are
batched: one KD-tree pair query at the largest radius, then per-point moment sums with
``np.bincount``, split by radius shell and by same-cloud / other-cloud pair (the joint
sums are both); there is no Python loop over points.

:class:`Coral` wraps the score as a small feature vector for the alignment classifier
(``quality.coral_classifier``); the baselines it is compared with and the registry of
scorers by name are in :mod:`quality.scorers`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from worlds.errors import InputError

# Entropy of a d = 2 Gaussian: H = 1/2 ln((2 pi e)^2 det S) = ln(2 pi e) + 1/2 ln det S.
ENTROPY_CONST_2D = math.log(2.0 * math.pi * math.e)


def as_cloud(points: ArrayLike, field: str) -> NDArray[np.float64]:
    """Validate a 2D cloud: a float ``(N, 2)`` array (``N`` may be 0; NaN rows allowed)."""
    p = np.asarray(points, dtype=float)
    if p.size == 0:
        return np.zeros((0, 2))
    if p.ndim != 2 or p.shape[1] != 2:
        raise InputError(f"need an (N, 2) array of x, y points, got shape {p.shape}", field=field)
    return p


@dataclass(frozen=True, eq=False)
class CoralResult:
    """CorAl of one pair of clouds.

    Per-point arrays cover the points of ``a`` then ``b`` in input order (``N = Na + Nb``)
    and hold NaN where a point is not scored: a NaN input point, no neighbour from the
    other cloud within the radius (outside the overlap), or too few neighbours.

    Args:
        joint: Mean joint entropy over the scored points (nats); NaN if none.
        separate: Mean separate entropy over the scored points (nats); NaN if none.
        overlap: Scored points / ``N`` (0 for empty input).
        valid: ``overlap >= min_overlap`` (and at least one scored point).
        point_joint: ``(N,)`` joint entropy per point.
        point_separate: ``(N,)`` separate entropy per point.
    """

    joint: float
    separate: float
    overlap: float
    valid: bool
    point_joint: NDArray[np.float64]
    point_separate: NDArray[np.float64]

    @property
    def diff(self) -> float:
        """``joint - separate`` (nats): near 0 when aligned, larger when misaligned."""
        return self.joint - self.separate

    @property
    def point_diff(self) -> NDArray[np.float64]:
        """``(N,)`` per-point ``joint - separate``: high where the two clouds disagree."""
        return self.point_joint - self.point_separate

    @property
    def point_scored(self) -> NDArray[np.bool_]:
        """``(N,)`` mask of the scored points."""
        return np.isfinite(self.point_joint)


# How the moment sums of a pair's offset d = p_j - p_i enter its second point j, which
# sees the offset -d: the first moments flip sign, the second moments do not.
_REVERSED_SIGN = np.array([-1.0, -1.0, 1.0, 1.0, 1.0])


def _pair_sums(
    i: NDArray[np.intp],
    j: NDArray[np.intp],
    dx: NDArray[np.float64],
    dy: NDArray[np.float64],
    category: NDArray[np.intp],
    n: int,
    n_categories: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-point neighbour counts and offset moment sums from unordered neighbour pairs,
    split by a category of the pair.

    Each pair ``(i, j)`` makes ``j`` a neighbour of ``i`` (offset ``d``) and ``i`` one of
    ``j`` (offset ``-d``). One ``np.bincount`` per side and moment over
    ``point * n_categories + category`` accumulates every category at once.

    Args:
        i: ``(P,)`` first point of each pair.
        j: ``(P,)`` second point of each pair.
        dx: ``(P,)`` x of ``p_j - p_i`` (m).
        dy: ``(P,)`` y of ``p_j - p_i`` (m).
        category: ``(P,)`` category of each pair, in ``[0, n_categories)``.
        n: Number of points.
        n_categories: Number of categories.

    Returns:
        ``count (n, C)`` neighbours of each point (itself excluded) in each category and
        ``sums (n, C, 5)`` ``[sum dx, sum dy, sum dx^2, sum dx dy, sum dy^2]`` over their
        offsets.
    """
    size = n * n_categories
    bin_i = i * n_categories + category
    bin_j = j * n_categories + category
    count = np.bincount(bin_i, minlength=size) + np.bincount(bin_j, minlength=size)
    sums = np.stack(
        [
            np.bincount(bin_i, w, minlength=size) + sign * np.bincount(bin_j, w, minlength=size)
            for w, sign in zip((dx, dy, dx * dx, dx * dy, dy * dy), _REVERSED_SIGN, strict=True)
        ],
        axis=-1,
    )
    return count.reshape(n, n_categories).astype(float), sums.reshape(n, n_categories, 5)


def _entropies(
    count: NDArray[np.float64], sums: NDArray[np.float64], noise_var_m2: float
) -> NDArray[np.float64]:
    """Differential entropy of the regularised covariance of each neighbourhood.

    A neighbourhood is the query point (offset 0) and its ``count`` neighbours, whose
    offset moments are ``sums`` (see :func:`_pair_sums`). With ``n = count + 1``,
    ``S = (s2 - s1 s1^T / n) / n + noise_var * I`` and ``H = ln(2 pi e) + 1/2 ln det S``.
    The covariance is the maximum-likelihood one (``1 / n``, as the authors' 3D code):
    a cloud merged with a copy of itself then has exactly its own entropy.
    Returns ``(N,)`` nats, NaN where ``det S <= 0``.
    """
    n = count + 1.0
    mx, my = sums[:, 0] / n, sums[:, 1] / n
    sxx = sums[:, 2] / n - mx * mx + noise_var_m2
    sxy = sums[:, 3] / n - mx * my
    syy = sums[:, 4] / n - my * my + noise_var_m2
    det = sxx * syy - sxy * sxy
    with np.errstate(divide="ignore", invalid="ignore"):
        h = ENTROPY_CONST_2D + 0.5 * np.log(det)
    return np.where(det > 0.0, h, np.nan)


def coral_radii(
    points_a: ArrayLike,
    points_b: ArrayLike,
    radii_m: tuple[float, ...],
    min_points: int = 5,
    min_other: int = 1,
    noise_std_m: float = 0.02,
    min_overlap: float = 0.1,
) -> tuple[CoralResult, ...]:
    """:func:`coral` at several radii from one KD-tree query (at the largest radius).

    Args:
        points_a: ``(Na, 2)`` reference cloud (m, common frame). NaN rows are ignored.
        points_b: ``(Nb, 2)`` source cloud (m, same frame).
        radii_m: Neighbourhood radii (m), at least one.
        min_points: See :func:`coral`.
        min_other: See :func:`coral`.
        noise_std_m: See :func:`coral`.
        min_overlap: See :func:`coral`.

    Returns:
        One :class:`CoralResult` per radius, in the order of ``radii_m``.
    """
    a = as_cloud(points_a, "points_a")
    b = as_cloud(points_b, "points_b")
    radii = tuple(float(r) for r in radii_m)
    if not (
        radii and min(radii) > 0.0 and noise_std_m >= 0.0 and min_points >= 2 and min_other >= 1
    ):
        raise InputError(
            "need radii > 0, noise_std_m >= 0, min_points >= 2 and min_other >= 1",
            field="coral",
        )
    union = np.concatenate([a, b])
    finite = np.all(np.isfinite(union), axis=1)
    label = np.concatenate([np.zeros(len(a), np.int8), np.ones(len(b), np.int8)])[finite]
    pts = union[finite]
    if min(np.count_nonzero(label == 0), np.count_nonzero(label == 1)) == 0:
        return tuple(
            _result(np.full(len(union), np.nan), np.full(len(union), np.nan), min_overlap)
            for _ in radii
        )
    # Each unordered pair within the largest radius is a neighbour of both of its points.
    # A pair's category is its shell (the smallest radius it lies within) and whether it
    # joins the two clouds; a radius's sums are those of its shell and the ones inside.
    pair = cKDTree(pts).query_pairs(max(radii), output_type="ndarray")
    i, j = pair[:, 0].copy(), pair[:, 1].copy()
    x, y = pts[:, 0].copy(), pts[:, 1].copy()  # 1-D gathers: far faster than pts[j]
    dx, dy = x[j] - x[i], y[j] - y[i]
    d2 = dx * dx + dy * dy
    order = np.argsort(radii)
    shell = np.zeros(len(i), np.intp)
    for radius in np.asarray(radii)[order[:-1]]:
        shell += d2 > radius * radius
    other = (label[i] != label[j]).astype(np.intp)
    count, sums = _pair_sums(i, j, dx, dy, 2 * shell + other, len(pts), 2 * len(radii))
    count = np.cumsum(count.reshape(len(pts), len(radii), 2), axis=1)
    sums = np.cumsum(sums.reshape(len(pts), len(radii), 2, 5), axis=1)
    results: list[CoralResult] = [None] * len(radii)  # type: ignore[list-item]
    for k, r in enumerate(order):
        n_sep, n_other = count[:, k, 0], count[:, k, 1]
        h_joint = _entropies(n_sep + n_other, sums[:, k, 0] + sums[:, k, 1], noise_std_m**2)
        h_sep = _entropies(n_sep, sums[:, k, 0], noise_std_m**2)
        scored = (
            (n_other >= min_other)
            & (n_sep + 1.0 >= min_points)
            & np.isfinite(h_joint)
            & np.isfinite(h_sep)
        )
        point_joint = np.full(len(union), np.nan)
        point_sep = np.full(len(union), np.nan)
        point_joint[finite] = np.where(scored, h_joint, np.nan)
        point_sep[finite] = np.where(scored, h_sep, np.nan)
        results[r] = _result(point_joint, point_sep, min_overlap)
    return tuple(results)


def _result(
    point_joint: NDArray[np.float64], point_sep: NDArray[np.float64], min_overlap: float
) -> CoralResult:
    """Pool per-point entropies (NaN where not scored) into a :class:`CoralResult`."""
    n_scored = int(np.count_nonzero(np.isfinite(point_joint)))
    if n_scored == 0:
        return CoralResult(np.nan, np.nan, 0.0, False, point_joint, point_sep)
    overlap = n_scored / len(point_joint)
    return CoralResult(
        joint=float(np.nanmean(point_joint)),
        separate=float(np.nanmean(point_sep)),
        overlap=overlap,
        valid=overlap >= min_overlap,
        point_joint=point_joint,
        point_separate=point_sep,
    )


def coral(
    points_a: ArrayLike,
    points_b: ArrayLike,
    radius_m: float = 0.3,
    min_points: int = 5,
    min_other: int = 1,
    noise_std_m: float = 0.02,
    min_overlap: float = 0.1,
) -> CoralResult:
    """CorAl alignment score of two 2D clouds placed in one common frame.

    Every point ``q`` of both clouds is a query. Its *separate* neighbourhood is the
    points of its own cloud within ``radius_m`` (``q`` included), its *joint*
    neighbourhood the points of both clouds within ``radius_m``. ``q`` is scored if at
    least ``min_other`` neighbours come from the other cloud (the overlap rule) and the
    separate neighbourhood has at least ``min_points`` points. Each neighbourhood's
    entropy is that of its covariance (``1 / n``) plus ``noise_std_m^2 I``:
    the regulariser keeps a straight wall, whose covariance is nearly singular, at a
    finite entropy set by the sensor noise.

    Args:
        points_a: ``(Na, 2)`` reference cloud (m, common frame). NaN rows are ignored.
        points_b: ``(Nb, 2)`` source cloud (m, same frame).
        radius_m: Neighbourhood radius (m). 0.3 m is the authors' lidar setting (ECMR
            2021, ETH runs).
        min_points: Least points in a neighbourhood for a Gaussian (the authors use 3).
        min_other: Least neighbours from the other cloud for a point to count.
        noise_std_m: Standard deviation of the isotropic regulariser (m), about the
            range noise; must be positive for straight walls to score.
        min_overlap: Least scored fraction of all points for ``valid`` (the authors'
            0.1); informative only: the classifier features do not depend on it.

    Returns:
        Mean joint and separate entropy over the scored points, the overlap fraction,
        validity and the per-point entropies. Empty, single-point, all-NaN or
        non-overlapping clouds give ``valid=False`` with NaN means and overlap 0.
    """
    return coral_radii(
        points_a, points_b, (radius_m,), min_points, min_other, noise_std_m, min_overlap
    )[0]


@dataclass(frozen=True)
class Coral:
    """CorAl at two radii as classifier features (see :func:`coral`).

    The features are ``[joint, separate, overlap, median_diff]`` at ``radius_m`` followed
    by ``[joint, separate]`` at ``wide_radius_m``. ``median_diff`` is the median of the
    per-point ``joint - separate``: a shift moves every point on a surface across it,
    while the few points where one scan simply sees more of a surface than the other
    (the end of a wall, an occlusion edge) leave the median alone. The small radius
    resolves small misalignments; the wide one sees more of each surface, so an aligned
    pair of scans taken far apart, or of a sparse scene, still has well-filled
    neighbourhoods. The radii were picked among 0.15 to 0.7 m by training on the Intel
    lab and testing on the 8 other CARMEN buildings: a radius below 0.3 m alone catches
    more 5 cm errors but calls many aligned pairs of the sparse buildings misaligned.

    Args:
        radius_m: Neighbourhood radius (m); 0.3 m is the authors' lidar setting.
        wide_radius_m: The second radius (m).
        min_points: See :func:`coral`.
        min_other: See :func:`coral`.
        noise_std_m: See :func:`coral`.
        min_overlap: See :func:`coral` (``valid`` only; the features ignore it).
    """

    radius_m: float = 0.3
    wide_radius_m: float = 0.5
    min_points: int = 5
    min_other: int = 1
    noise_std_m: float = 0.02
    min_overlap: float = 0.1

    name: ClassVar[str] = "coral"
    feature_names: ClassVar[tuple[str, ...]] = (
        "joint",
        "separate",
        "overlap",
        "median_diff",
        "joint_wide",
        "separate_wide",
    )

    def scores(self, points_a: ArrayLike, points_b: ArrayLike) -> tuple[CoralResult, CoralResult]:
        """:func:`coral` at ``radius_m`` and at ``wide_radius_m`` (one KD-tree query)."""
        small, wide = coral_radii(
            points_a,
            points_b,
            (self.radius_m, self.wide_radius_m),
            min_points=self.min_points,
            min_other=self.min_other,
            noise_std_m=self.noise_std_m,
            min_overlap=self.min_overlap,
        )
        return small, wide

    def score(self, points_a: ArrayLike, points_b: ArrayLike) -> CoralResult:
        """:func:`coral` at ``radius_m`` with this scorer's parameters."""
        return coral(
            points_a,
            points_b,
            radius_m=self.radius_m,
            min_points=self.min_points,
            min_other=self.min_other,
            noise_std_m=self.noise_std_m,
            min_overlap=self.min_overlap,
        )

    @staticmethod
    def features_of(small: CoralResult, wide: CoralResult) -> NDArray[np.float64]:
        """The features of a pair's results at ``radius_m`` and ``wide_radius_m``; all
        NaN when no point is scored at ``radius_m``.

        As in the authors' 2D code the features do not depend on ``valid``: a pair with
        little overlap keeps its entropies, and the overlap feature tells the classifier
        how much they are worth. (Calling such pairs misaligned outright rejected 11 to
        28 % of the aligned pairs of three sparse CARMEN buildings: Freiburg campus,
        Edmonton, Acapulco.)
        """
        if not small.point_scored.any():
            return np.full(len(Coral.feature_names), np.nan)
        median = float(np.median(small.point_diff[small.point_scored]))
        x = np.array(
            [small.joint, small.separate, small.overlap, median, wide.joint, wide.separate]
        )
        return x if np.all(np.isfinite(x)) else np.full(len(x), np.nan)

    def features(self, points_a: ArrayLike, points_b: ArrayLike) -> NDArray[np.float64]:
        return self.features_of(*self.scores(points_a, points_b))
