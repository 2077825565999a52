"""Which cells of a mapping defect a map-only method could see, and the AP that allows.

A pose corruption (:func:`quality.maps.build.corrupt_poses`) moves every scan from its
``first_scan`` on by a share of one rigid error (:func:`quality.maps.build.error_share`:
0 before, rising over the drift segment of a missed loop closure, 1 after it; 0 or 1
for a registration jump). The damaged map is the sum of the beams of all scans at the
corrupted poses. Where a cell's evidence comes from scans that all carry the same error,
the damaged map there is a rigid copy of what those scans saw: locally a correct map,
nothing a method looking at the map alone could tell from one (the rest of the map is
not wrong there, only placed elsewhere). Only where scans with different errors meet do
their pictures disagree (doubled or cleared walls, frayed edges).

**Definition.** The scans are put in error groups: group ``ceil(share * n)``, with ``n``
the number of steps into which the full error is cut so that points within the beams'
range move by at most one cell from one step to the next
(:func:`error_groups`; a registration jump gives two groups, before and after the jump;
a loop closure the scans before the drift, ``n`` slices of the drift segment, the last
slice together with the scans after it). A cell is **mixed** if the beams (hit or
passing through, the map builder's own ray casting, :func:`quality.maps.build.cast_scans`)
of scans of at least two groups touch it in the damaged map. A defect-mask cell is
**observable** with context ``r`` cells if a mixed cell lies within ``r`` cells
(Euclidean) of it; ``r = 0`` asks for the cell itself to be mixed. The definition is
generous to the methods (neighbouring drift slices differ by less than a cell and a
mixed cell whose groups agree counts all the same), so the bound below is an upper one.

:func:`oracle_average_precision` is the expected per-cell average precision of an oracle
that ranks every observable mask cell first and the other cells of the evaluation domain
in random order, optionally in strata (for instance the damaged map's cell state and the
distance to its nearest wall) ranked by each stratum's true defect rate on the map
itself: the best a score can do that cannot rank unobservable defect cells above
ordinary cells of the same stratum. :func:`expected_average_precision` computes the
expectation exactly for any ranking in blocks of tied, randomly ordered cells.

Pure numpy/scipy; frames as :mod:`quality.maps.build`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from quality.maps.build import MapBuildConfig, PoseCorruption, cast_scans, error_share
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import Scan

# Distance buckets (cells) of the strata of :func:`wall_strata`: 0, 1, ..., 10, > 10.
STRATUM_MAX_CELLS = 10
# Strata of :func:`wall_strata`: three cell states times the distance buckets.
N_STRATA = 3 * (STRATUM_MAX_CELLS + 2)


def error_groups(
    corruption: PoseCorruption, n_scans: int, config: MapBuildConfig
) -> NDArray[np.int64]:
    """``(K,)`` error group of every scan (see the module doc).

    ``n = ceil((|t| + max_range * |yaw|) / resolution)`` steps of the full error
    ``(t, yaw)`` move a point within ``max_range`` of its scan by at most one cell each.
    """
    dx, dy, dyaw = corruption.error
    reach_m = np.hypot(dx, dy) + config.max_range_m * abs(dyaw)
    n = max(int(np.ceil(reach_m / config.resolution_m)), 1)
    share = error_share(n_scans, corruption.first_scan, corruption.last_scan)
    return np.ceil(share * n - 1e-9).astype(np.int64)


def mixed_cells(
    scans: Sequence[Scan],
    poses: NDArray[np.float64],
    groups: NDArray[np.int64],
    config: MapBuildConfig,
    frame: tuple[NDArray[np.float64], tuple[int, int]],
    progress: Callable[[int, int], None] | None = None,
) -> NDArray[np.bool_]:
    """``(H, W)`` bool: cells touched by the beams of scans of at least two groups.

    Args:
        scans: The scans.
        poses: ``(K, 3)`` the poses the map was built at (the corrupted ones).
        groups: ``(K,)`` integer group of each scan.
        config: Mapping parameters (as the map was built).
        frame: ``(origin, shape)`` of the map.
        progress: ``progress(done, total)`` scans after each chunk.

    Raises:
        InputError: ``groups`` not one per scan.
    """
    groups = np.asarray(groups, dtype=np.int64)
    if groups.shape != (len(scans),):
        raise InputError(f"need {len(scans)} scan groups, got shape {groups.shape}", field="groups")
    h, w = frame[1]
    lowest = np.full(h * w, np.iinfo(np.int64).max)
    highest = np.full(h * w, np.iinfo(np.int64).min)
    for hits, hit_scans, misses, miss_scans in cast_scans(scans, poses, config, frame, progress):
        cells = np.concatenate([hits, misses])
        label = groups[np.concatenate([hit_scans, miss_scans])]
        np.minimum.at(lowest, cells, label)
        np.maximum.at(highest, cells, label)
    return (highest > lowest).reshape(h, w)


def observable_cells(
    mask: NDArray[np.bool_], mixed: NDArray[np.bool_], context_cells: float = 0.0
) -> NDArray[np.bool_]:
    """``(H, W)`` bool: mask cells within ``context_cells`` (Euclidean) of a mixed cell."""
    if context_cells <= 0:
        return mask & mixed
    if not mixed.any():
        return np.zeros_like(mask)
    return mask & (ndimage.distance_transform_edt(~mixed) <= context_cells)


def wall_strata(grid: OccupancyGrid) -> NDArray[np.int64]:
    """``(H, W)`` stratum of every cell, 0 to :data:`N_STRATA` - 1: its state (free,
    occupied, unknown) and its distance in cells to the nearest occupied cell, 0 to
    :data:`STRATUM_MAX_CELLS` (more is one bucket): what a map-only score can know of a
    cell's kind. The same kind has the same stratum on every map."""
    state = np.where(grid.free, 0, np.where(grid.occupied, 1, 2))
    occupied = grid.occupied
    if occupied.any():
        distance = np.rint(ndimage.distance_transform_edt(~occupied)).astype(np.int64)
    else:
        distance = np.full(grid.shape, STRATUM_MAX_CELLS + 1)
    return state * (STRATUM_MAX_CELLS + 2) + np.minimum(distance, STRATUM_MAX_CELLS + 1)


def kind_prior_rates(
    examples: Iterable[tuple[OccupancyGrid, NDArray[np.bool_], NDArray[np.bool_]]],
) -> NDArray[np.float64]:
    """``(N_STRATA,)`` defect rate of every stratum (:func:`wall_strata`) over damaged maps
    with known masks: the **kind prior**, the share of each kind of cell a mapping defect
    changed. A stratum no example holds has rate 0.

    Args:
        examples: ``(damaged grid, (H, W) bool mask, (H, W) bool evaluation domain)``; only
            domain cells count.
    """
    cells = np.zeros(N_STRATA)
    defects = np.zeros(N_STRATA)
    for grid, mask, domain in examples:  # a loop over the training maps
        strata = wall_strata(grid)[domain]
        cells += np.bincount(strata, minlength=N_STRATA)
        defects += np.bincount(strata, weights=mask[domain], minlength=N_STRATA)
    return np.divide(defects, cells, out=np.zeros(N_STRATA), where=cells > 0)


def kind_prior_score(grid: OccupancyGrid, rates: NDArray[np.float64]) -> NDArray[np.float32]:
    """``(H, W)`` float32 kind prior of every cell of ``grid``: its stratum's rate
    (:func:`kind_prior_rates`), a map-only score that knows nothing but the cell's kind.

    Raises:
        InputError: ``rates`` not of length :data:`N_STRATA`.
    """
    return kind_rates_array(rates)[wall_strata(grid)].astype(np.float32)


def kind_rates_array(rates: ArrayLike) -> NDArray[np.float64]:
    """``rates`` as the ``(N_STRATA,)`` float64 array of a kind prior.

    Raises:
        InputError: Not :data:`N_STRATA` values.
    """
    rates = np.asarray(rates, dtype=np.float64)
    if rates.shape != (N_STRATA,):
        raise InputError(
            f"a kind prior has {N_STRATA} rates, got {rates.size}",
            field="kind_rates",
            hint="retrain the detector with this version",
        )
    return rates


def expected_average_precision(sizes: NDArray[np.int64], positives: NDArray[np.int64]) -> float:
    """Exact expected average precision of a ranking in blocks, random order within each.

    The cells are ranked block after block; inside a block of ``n`` cells with ``p``
    positives the order is uniformly random. A positive at place ``j`` of a block after
    ``s`` cells holding ``q`` positives has precision ``(q + 1 + X) / (s + j)``, where
    ``X``, the other positives of the block before it, has mean
    ``(j - 1)(p - 1) / (n - 1)``; as that is linear in ``X`` the expectation is exact.

    Args:
        sizes: ``(B,)`` cells per block, in rank order.
        positives: ``(B,)`` positives per block.

    Returns:
        The expected AP (scikit-learn's definition for distinct scores), ``nan`` without
        positives.
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    positives = np.asarray(positives, dtype=np.int64)
    total = positives.sum()
    if total == 0:
        return float("nan")
    before = np.cumsum(sizes) - sizes
    positives_before = np.cumsum(positives) - positives
    keep = positives > 0
    owner = np.repeat(np.flatnonzero(keep), sizes[keep])
    start = np.cumsum(sizes[keep]) - sizes[keep]
    j = np.arange(len(owner)) - np.repeat(start, sizes[keep]) + 1.0
    n, p = sizes[owner].astype(float), positives[owner].astype(float)
    others = np.where(n > 1, (j - 1) * (p - 1) / np.maximum(n - 1, 1), 0.0)
    precision = (positives_before[owner] + 1 + others) / (before[owner] + j)
    return float(np.sum(p / n * precision) / total)


def oracle_average_precision(
    mask: NDArray[np.bool_],
    observable: NDArray[np.bool_],
    strata: NDArray[np.int64] | None = None,
) -> float:
    """Expected AP of the oracle of the module doc, over one evaluation domain.

    Args:
        mask: ``(N,)`` bool defect cells of the domain.
        observable: ``(N,)`` bool observable defect cells (a subset of ``mask``).
        strata: ``(N,)`` stratum of each cell (:func:`wall_strata`); the unobservable
            cells are ranked stratum by stratum, the stratum with the most defect cells
            per cell (among its unobservable ones) first; ``None`` one stratum.

    Raises:
        InputError: ``observable`` not within ``mask`` or the shapes differ.
    """
    mask, observable = np.ravel(mask), np.ravel(observable)
    if mask.shape != observable.shape or np.any(observable & ~mask):
        raise InputError("observable cells must be mask cells", field="observable")
    rest = ~observable
    key = np.zeros(rest.sum(), np.int64) if strata is None else np.ravel(strata)[rest]
    _, stratum = np.unique(key, return_inverse=True)
    sizes = np.bincount(stratum)
    positives = np.bincount(stratum, weights=mask[rest]).astype(np.int64)
    order = np.argsort(-positives / sizes, kind="stable")
    n_obs = int(observable.sum())
    return expected_average_precision(np.r_[n_obs, sizes[order]], np.r_[n_obs, positives[order]])
