"""CorAl: are two 2D point clouds correctly aligned? Differential entropy.

CorAl (Adolfsson et al., ECMR 2021 / RAS 2022; see ``shared/research/coral.md``) fits a
Gaussian to the neighbourhood of every point twice: within its own cloud (the *separate*
entropy) and within the union of both clouds (the *joint* entropy). Aligned clouds see the
same surfaces, so joint ~ separate; a misalignment smears the surfaces and joint > separate.
The separate entropy is the scene's own baseline, which is why the score transfers across
environments better than a raw residual.

All functions take clouds already placed in one common frame (usually the world frame:
``Scan.points()`` composed with each scan's pose). The neighbourhood statistics come from
one compiled (numba) pass: the points are binned into cells as wide as the largest radius,
each pair of neighbouring points is visited once and adds its offset's moments to both
points' sums, by radius shell and by same-cloud / other-cloud neighbour (the joint sums
are both), and the sums become entropies; there is no KD-tree and no Python loop over
points.

:class:`Coral` wraps the score as a small feature vector for the alignment classifier
(``quality.coral.classifier``); the baselines it is compared with and the registry of
scorers by name are in :mod:`quality.coral.scorers`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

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


# Cells of the neighbour search: at least the largest radius wide, and at most this many
# along an axis, so that a cell key stays well inside int64 for any finite cloud.
_MAX_CELLS_PER_AXIS = 2**20


@numba.njit(cache=True, inline="always")
def _entropy(count, s0, s1, s2, s3, s4, noise_var_m2):
    """Differential entropy of the regularised covariance of one neighbourhood.

    The neighbourhood is the query point (offset 0) and its ``count`` neighbours, whose
    offsets ``d`` have the moment sums ``s0..s4 = [sum dx, sum dy, sum dx^2, sum dx dy,
    sum dy^2]``. With ``n = count + 1``, ``S = (s2 - s1 s1^T / n) / n + noise_var * I``
    and ``H = ln(2 pi e) + 1/2 ln det S``. The covariance is the maximum-likelihood one
    (``1 / n``, as the authors' 3D code): a cloud merged with a copy of itself then has
    exactly its own entropy. Returns nats, NaN where ``det S <= 0``.
    """
    n = count + 1.0
    mx, my = s0 / n, s1 / n
    sxx = s2 / n - mx * mx + noise_var_m2
    sxy = s3 / n - mx * my
    syy = s4 / n - my * my + noise_var_m2
    det = sxx * syy - sxy * sxy
    return ENTROPY_CONST_2D + 0.5 * math.log(det) if det > 0.0 else math.nan


@numba.njit(cache=True)
def _point_entropies(a, b, radii_sq, noise_var_m2, min_points, min_other):
    """Per-point joint and separate entropies at each radius (NaN where not scored).

    The finite points of both clouds are binned into square cells at least the largest
    radius wide and sorted by cell. Each unordered pair within the largest radius is
    visited once, from the first of its points in that order: the rest of its own cell
    and the next cell on its row, then the three cells of the row above (one contiguous
    run of the sorted points each, found by binary search). The pair's offset
    ``d = p_j - p_i`` goes into both points' sums (``-d`` for ``j``: the first moments
    flip sign, the second do not), in the shell of the smallest radius it lies within,
    split by same-cloud / other-cloud neighbour. A radius's neighbourhood is its shell
    and the shells inside it; the joint one has both clouds' neighbours, the separate one
    the point's own cloud's. A point is scored at a radius when it has at least
    ``min_other`` neighbours from the other cloud, its separate neighbourhood at least
    ``min_points`` points (itself included) and both entropies are finite.

    Args:
        a, b: ``(Na, 2)`` and ``(Nb, 2)`` clouds (m); rows with a NaN are not scored.
        radii_sq: ``(R,)`` squared radii, ascending (m^2).
        noise_var_m2: Variance of the isotropic regulariser (m^2).
        min_points, min_other: See :func:`coral`.

    Returns:
        ``joint (R, Na + Nb)`` and ``separate (R, Na + Nb)`` entropies (nats) of the
        points of ``a`` then ``b``, and per radius ``(R,)`` the number of scored points
        and the sums of their joint and separate entropies.
    """
    n_all, n_radii = len(a) + len(b), len(radii_sq)
    joint = np.full((n_radii, n_all), np.nan)
    separate = np.full((n_radii, n_all), np.nan)
    scored = np.zeros(n_radii, np.int64)
    sum_joint = np.zeros(n_radii)
    sum_sep = np.zeros(n_radii)
    # The finite points of the union: coordinates, cloud (0 for a, 1 for b), input row.
    x, y = np.empty(n_all), np.empty(n_all)
    label, row_of = np.empty(n_all, np.int8), np.empty(n_all, np.int64)
    n = 0
    for r in range(n_all):
        p = a[r] if r < len(a) else b[r - len(a)]
        if math.isfinite(p[0]) and math.isfinite(p[1]):
            x[n], y[n], label[n], row_of[n] = p[0], p[1], 0 if r < len(a) else 1, r
            n += 1
    if n == 0:
        return joint, separate, scored, sum_joint, sum_sep
    r2_max = radii_sq[n_radii - 1]
    x0, y0 = x[:n].min(), y[:n].min()
    span = max(x[:n].max() - x0, y[:n].max() - y0)
    cell = max(math.sqrt(r2_max), span / _MAX_CELLS_PER_AXIS)
    # Cell indices start at 1 and rows are 3 cells wider than needed, so the block of any
    # point has non-negative keys and never wraps into the next row.
    cx = np.floor((x[:n] - x0) / cell).astype(np.int64) + 1
    cy = np.floor((y[:n] - y0) / cell).astype(np.int64) + 1
    width = cx.max() + 2
    key = cy * width + cx
    order = np.argsort(key, kind="mergesort")
    sorted_key = key[order]
    xs, ys, ls = x[order], y[order], label[order]
    # Per sorted point, shell and cloud (own 0, other 1): neighbour count and the 5
    # offset moment sums.
    acc = np.zeros((n, n_radii, 2, 6))
    for i in range(n):
        xi, yi, li, ki = xs[i], ys[i], ls[i], sorted_key[i]
        for lo, hi in (
            (i + 1, np.searchsorted(sorted_key, ki + 1, side="right")),
            (
                np.searchsorted(sorted_key, ki + width - 1, side="left"),
                np.searchsorted(sorted_key, ki + width + 1, side="right"),
            ),
        ):
            for j in range(lo, hi):
                dx, dy = xs[j] - xi, ys[j] - yi
                d2 = dx * dx + dy * dy
                if d2 > r2_max:
                    continue
                k = 0
                while d2 > radii_sq[k]:
                    k += 1
                o = 1 if ls[j] != li else 0
                dxx, dxy, dyy = dx * dx, dx * dy, dy * dy
                acc[i, k, o, 0] += 1.0
                acc[i, k, o, 1] += dx
                acc[i, k, o, 2] += dy
                acc[i, k, o, 3] += dxx
                acc[i, k, o, 4] += dxy
                acc[i, k, o, 5] += dyy
                acc[j, k, o, 0] += 1.0
                acc[j, k, o, 1] -= dx
                acc[j, k, o, 2] -= dy
                acc[j, k, o, 3] += dxx
                acc[j, k, o, 4] += dxy
                acc[j, k, o, 5] += dyy
    for i in range(n):
        for k in range(n_radii):
            if k > 0:
                acc[i, k] += acc[i, k - 1]
            own, other = acc[i, k, 0], acc[i, k, 1]
            if other[0] < min_other or own[0] + 1.0 < min_points:
                continue
            h_sep = _entropy(own[0], own[1], own[2], own[3], own[4], own[5], noise_var_m2)
            h_joint = _entropy(
                own[0] + other[0],
                own[1] + other[1],
                own[2] + other[2],
                own[3] + other[3],
                own[4] + other[4],
                own[5] + other[5],
                noise_var_m2,
            )
            if math.isfinite(h_joint) and math.isfinite(h_sep):
                row = row_of[order[i]]
                joint[k, row] = h_joint
                separate[k, row] = h_sep
                scored[k] += 1
                sum_joint[k] += h_joint
                sum_sep[k] += h_sep
    return joint, separate, scored, sum_joint, sum_sep


def coral_radii(
    points_a: ArrayLike,
    points_b: ArrayLike,
    radii_m: tuple[float, ...],
    min_points: int = 5,
    min_other: int = 1,
    noise_std_m: float = 0.02,
    min_overlap: float = 0.1,
) -> tuple[CoralResult, ...]:
    """:func:`coral` at several radii from one neighbour pass (at the largest radius).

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
    order = sorted(range(len(radii)), key=radii.__getitem__)
    joint, separate, scored, sum_joint, sum_sep = _point_entropies(
        a, b, np.array([radii[k] ** 2 for k in order]), noise_std_m**2, min_points, min_other
    )
    n_all = len(a) + len(b)
    results: list[CoralResult] = [None] * len(radii)  # type: ignore[list-item]
    for k, r in enumerate(order):
        if scored[k] == 0:
            results[r] = CoralResult(np.nan, np.nan, 0.0, False, joint[k], separate[k])
            continue
        overlap = int(scored[k]) / n_all
        results[r] = CoralResult(
            joint=float(sum_joint[k] / scored[k]),
            separate=float(sum_sep[k] / scored[k]),
            overlap=overlap,
            valid=overlap >= min_overlap,
            point_joint=joint[k],
            point_separate=separate[k],
        )
    return tuple(results)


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
        """:func:`coral` at ``radius_m`` and at ``wide_radius_m`` (one neighbour pass)."""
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
