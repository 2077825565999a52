"""Occupancy grids from laser scans and poses, and the mapping defects of corrupted poses.

:func:`build_grid` is the log-odds occupancy mapping of a 2-D laser log (Moravec and
Elfes; Thrun et al., *Probabilistic Robotics*, ch. 9): every beam adds ``free_logodds``
to each cell it passes through and ``hit_logodds`` to the cell of its end point. The
updates are summed without clamping, so the map does not depend on the order of the
scans and all beams of a chunk of scans are cast at once (samples every half cell along
each beam, repeated cells of a beam dropped, one ``bincount`` per chunk). A cell is
occupied when its log-odds is above ``occupied_logodds``, free when it is below
``free_logodds``, and unknown when no beam reached it or its evidence is in between.

:func:`corrupt_poses` makes the two mapping errors the source study names, with the
ground truth known:

* ``registration``: one scan-to-scan registration mistake, a rigid jump between scans
  ``k - 1`` and ``k`` that every later pose inherits;
* ``loop_closure``: a missed loop closure, drift that grows linearly over a segment of
  the trajectory (rotation about the segment's first pose plus a translation), and that
  every pose after the segment keeps.

Rebuilding the map from the corrupted poses on the clean map's frame and comparing the
two (:func:`defect_mask`) gives the cells the defect changed.

Frames: poses and points in the world frame (m, rad); the grid follows
:class:`~worlds.grid.OccupancyGrid` (row 0 at the bottom, ``origin`` its lower-left
corner). Pure numpy; reading logs and writing files is :mod:`testbed.studies.log_maps`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from worlds.config import Count, PositiveFloat, Real, stage
from worlds.errors import InputError
from worlds.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from worlds.lidar import Scan
from worlds.se2 import compose, inverse

POSE_DEFECTS = ("registration", "loop_closure")

# Beams are sampled every this fraction of a cell: fine enough to visit every cell a
# beam crosses but for corner-grazing ones (whose share of the beam is tiny).
SAMPLES_PER_CELL = 2
# Samples cast per chunk of scans (bounds the memory of the vectorised casting).
CHUNK_SAMPLES = 4_000_000


@stage("map_build")
class MapBuildConfig:
    """Log-odds occupancy mapping of a laser log.

    Args:
        resolution_m: Cell side (m).
        max_range_m: Beams are used up to this range; a longer reading clears cells up to
            it and marks no hit (gmapping's ``maxUrange``). No-returns are skipped.
        hit_logodds: Log-odds added to the cell a beam ends in (0.85 is p = 0.7).
        miss_logodds: Log-odds added to each cell a beam passes through (-0.4 is p = 0.4):
            one hit outweighs two passes.
        occupied_logodds: A cell whose log-odds is above this is occupied.
        free_logodds: A cell whose log-odds is below this is free; in between, or never
            reached by a beam, it is unknown.
        margin_m: Border of unknown cells around the scanned area (room for the map of
            corrupted poses, which is built on the clean map's frame).
    """

    resolution_m: PositiveFloat = 0.05
    max_range_m: PositiveFloat = 20.0
    hit_logodds: PositiveFloat = 0.85
    miss_logodds: Real = -0.4
    occupied_logodds: Real = 0.0
    free_logodds: Real = 0.0
    margin_m: PositiveFloat = 2.0


@stage("pose_defect")
class PoseDefectConfig:
    """Size and place of the pose corruption of a mapping defect.

    Args:
        start_fraction: Range of where the defect starts, as a fraction of the scans
            (the jump's scan ``k`` or the drift segment's first scan).
        jump_m: Range of the length of a registration jump (m), random direction.
        jump_deg: Range of the size of its rotation (deg), random sign.
        drift_m: Range of the translation drift at the end of a loop segment (m).
        drift_deg: Range of the rotation drift at its end (deg), random sign.
        segment_fraction: Length of the drift segment, as a fraction of the scans.
        min_scans: Fewest scans a log needs for a defect.
    """

    start_fraction: tuple[Real, Real] = (0.5, 0.8)
    jump_m: tuple[PositiveFloat, PositiveFloat] = (0.3, 0.6)
    jump_deg: tuple[PositiveFloat, PositiveFloat] = (2.0, 5.0)
    drift_m: tuple[PositiveFloat, PositiveFloat] = (0.5, 1.0)
    drift_deg: tuple[PositiveFloat, PositiveFloat] = (3.0, 6.0)
    segment_fraction: Real = 0.15
    min_scans: Count = 10


@dataclass(frozen=True)
class PoseCorruption:
    """What :func:`corrupt_poses` did.

    Args:
        defect: One of :data:`POSE_DEFECTS`.
        first_scan: Index of the first scan whose pose changed.
        last_scan: Index of the scan where the error reached its full size (the jump's
            scan for ``registration``, the segment's end for ``loop_closure``).
        error: ``(3,)`` the full error ``(dx, dy, dyaw)`` in the frame of the first
            changed pose (m, rad).
    """

    defect: str
    first_scan: int
    last_scan: int
    error: tuple[float, float, float]


def grid_frame(
    scans: Sequence[Scan], poses: NDArray[np.float64], config: MapBuildConfig
) -> tuple[NDArray[np.float64], tuple[int, int]]:
    """Origin ``(3,)`` and shape ``(H, W)`` of a grid holding every pose and used beam end.

    Raises:
        InputError: No scans.
    """
    if not len(scans):
        raise InputError("no scans to build a map from", field="scans")
    points = [poses[:, :2]]
    for chunk in _chunks(scans, config):
        points.append(_beams(scans, poses, chunk, config.max_range_m)[1])
    xy = np.concatenate(points)
    low = xy.min(axis=0) - config.margin_m
    high = xy.max(axis=0) + config.margin_m
    res = config.resolution_m
    shape = tuple(int(v) for v in np.ceil((high - low) / res)[::-1])
    return np.array([low[0], low[1], 0.0]), (shape[0], shape[1])


def build_grid(
    scans: Sequence[Scan],
    poses: NDArray[np.float64] | None = None,
    config: MapBuildConfig | None = None,
    frame: tuple[NDArray[np.float64], tuple[int, int]] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> OccupancyGrid:
    """Occupancy grid of laser scans taken at given poses, by log-odds ray casting.

    Args:
        scans: The scans (beam angles in the sensor frame, ranges in m, ``inf`` no return).
        poses: ``(K, 3)`` sensor poses, world frame; ``None`` takes each scan's
            ``pose_world``.
        config: Mapping parameters.
        frame: ``(origin, shape)`` of the grid; ``None`` fits one to the data
            (:func:`grid_frame`). Beams leaving a given frame are cut at its border.
        progress: ``progress(done, total)`` scans after each chunk.

    Returns:
        The grid (cells FREE / OCCUPIED / UNKNOWN).

    Raises:
        InputError: No scans, a scan without a pose, or poses of the wrong shape.
    """
    config = config or MapBuildConfig()
    poses = _scan_poses(scans, poses)
    origin, shape = grid_frame(scans, poses, config) if frame is None else frame
    h, w = shape
    hits = np.zeros(h * w, np.int64)
    misses = np.zeros(h * w, np.int64)
    for chunk_hits, _, chunk_misses, _ in cast_scans(
        scans, poses, config, (origin, shape), progress, scan_indices=False
    ):
        hits += np.bincount(chunk_hits, minlength=h * w)
        misses += np.bincount(chunk_misses, minlength=h * w)
    logodds = config.hit_logodds * hits + config.miss_logodds * misses
    cells = np.full(h * w, UNKNOWN, np.int8)
    seen = (hits + misses) > 0
    cells[seen & (logodds < config.free_logodds)] = FREE
    cells[seen & (logodds > config.occupied_logodds)] = OCCUPIED
    return OccupancyGrid(cells.reshape(h, w), config.resolution_m, origin)


def cast_scans(
    scans: Sequence[Scan],
    poses: NDArray[np.float64],
    config: MapBuildConfig,
    frame: tuple[NDArray[np.float64], tuple[int, int]],
    progress: Callable[[int, int], None] | None = None,
    scan_indices: bool = True,
) -> Iterator[
    tuple[NDArray[np.int64], NDArray[np.int64] | None, NDArray[np.int64], NDArray[np.int64] | None]
]:
    """The cells the beams of the scans hit and pass through, one chunk of scans at a time.

    The ray casting of :func:`build_grid` (which sums these), for callers that need to
    know which scan touched which cell.

    Args:
        scans: The scans.
        poses: ``(K, 3)`` sensor poses, world frame.
        config: Mapping parameters.
        frame: ``(origin, shape)`` of the grid; beams leaving it are cut at its border.
        progress: ``progress(done, total)`` scans after each chunk.
        scan_indices: Also give each cell's scan; ``False``: ``None`` instead (a gather
            per passed cell that :func:`build_grid` has no use for).

    Yields:
        ``(hits, hit_scans, misses, miss_scans)``: flat cell indices ``iy * W + ix`` of the
        chunk's beam end cells and passed-through cells, each with the index of the scan
        whose beam it was.
    """
    origin, shape = frame
    for chunk in _chunks(scans, config):
        yield _cast(scans, poses, chunk, config, origin, shape, scan_indices)
        if progress is not None:
            progress(int(chunk[-1]) + 1, len(scans))


def error_share(n_scans: int, first: int, last: int) -> NDArray[np.float64]:
    """``(K,)`` share of a pose corruption's full error each pose carries.

    0 before ``first``, rising linearly to 1 at ``last`` (at once for a jump,
    ``first == last``), 1 after.
    """
    steps = np.arange(n_scans) - (first - 1)
    return np.clip(steps / max(last - first + 1, 1), 0.0, 1.0)


def corrupt_poses(
    poses: NDArray[np.float64],
    defect: str,
    rng: np.random.Generator,
    config: PoseDefectConfig | None = None,
) -> tuple[NDArray[np.float64], PoseCorruption]:
    """Poses with a registration mistake or a missed loop closure (see the module doc).

    Args:
        poses: ``(K, 3)`` clean poses in trajectory order, world frame.
        defect: One of :data:`POSE_DEFECTS`.
        rng: Source of the place, direction and size of the error.
        config: Sizes of the error.

    Returns:
        The corrupted ``(K, 3)`` poses (those before the defect unchanged) and what was done.

    Raises:
        InputError: An unknown defect, or fewer than ``config.min_scans`` poses.
    """
    config = config or PoseDefectConfig()
    if defect not in POSE_DEFECTS:
        raise InputError(
            f"unknown defect {defect!r}",
            field="defect",
            hint=f"use one of {', '.join(POSE_DEFECTS)}",
        )
    k_total = len(poses)
    if k_total < config.min_scans:
        raise InputError(
            f"the log has {k_total} scans, a mapping defect needs {config.min_scans}",
            field="scans",
            hint="use a longer log",
        )
    low, high = (round(f * (k_total - 1)) for f in config.start_fraction)
    first = int(rng.integers(max(low, 1), max(high, low + 1, 2)))
    if defect == "registration":
        length_m = rng.uniform(*config.jump_m)
        yaw = rng.choice([-1.0, 1.0]) * np.deg2rad(rng.uniform(*config.jump_deg))
        last = first
    else:
        length_m = rng.uniform(*config.drift_m)
        yaw = rng.choice([-1.0, 1.0]) * np.deg2rad(rng.uniform(*config.drift_deg))
        last = min(first + max(round(config.segment_fraction * k_total), 1), k_total - 1)
    direction = rng.uniform(-np.pi, np.pi)
    error = np.array([length_m * np.cos(direction), length_m * np.sin(direction), yaw])
    share = error_share(k_total, first, last)
    # The error is a motion in the frame of the pose before the defect: pose j becomes
    # anchor * (share * error) * anchor^-1 * pose_j, a rigid motion of the later map.
    anchor = poses[first - 1]
    local = compose(inverse(anchor), poses)
    moved = compose(compose(anchor, share[:, None] * error), local)
    out = np.where(share[:, None] > 0.0, moved, poses)
    return out, PoseCorruption(defect, first, last, tuple(float(v) for v in error))


def defect_mask(clean: OccupancyGrid, damaged: OccupancyGrid) -> NDArray[np.bool_]:
    """``(H, W)`` bool cells whose state (free, occupied, unknown) differs between two maps.

    Raises:
        InputError: The maps differ in shape, resolution or origin.
    """
    same_frame = (
        clean.shape == damaged.shape
        and clean.resolution_m == damaged.resolution_m
        and np.array_equal(clean.origin, damaged.origin)
    )
    if not same_frame:
        raise InputError(
            "the maps are on different frames", field="map", hint="build both on one frame"
        )
    return clean.cells != damaged.cells


def _scan_poses(scans: Sequence[Scan], poses: NDArray[np.float64] | None) -> NDArray[np.float64]:
    if not len(scans):
        raise InputError("no scans to build a map from", field="scans")
    if poses is None:
        if any(s.pose_world is None for s in scans):
            raise InputError("a scan has no pose", field="scans", hint="give the poses")
        return np.array([s.pose_world for s in scans], dtype=float)
    poses = np.asarray(poses, dtype=float)
    if poses.shape != (len(scans), 3) or not np.all(np.isfinite(poses)):
        raise InputError(
            f"need ({len(scans)}, 3) finite poses, got shape {poses.shape}", field="poses"
        )
    return poses


def _chunks(scans: Sequence[Scan], config: MapBuildConfig) -> list[NDArray[np.int64]]:
    """Scan indices in consecutive chunks of at most about :data:`CHUNK_SAMPLES` samples.

    A scan's samples are counted from its ranges (cut at ``max_range_m``) and the step;
    a chunk holds at least one scan.
    """
    step = config.resolution_m / SAMPLES_PER_CELL
    per_scan = np.array(
        [
            np.sum(np.minimum(r[np.isfinite(r)], config.max_range_m) // step + 1)
            for r in (s.ranges_m for s in scans)
        ]
    )
    chunk_of = (np.cumsum(per_scan) - per_scan) // CHUNK_SAMPLES
    edges = np.flatnonzero(np.diff(chunk_of)) + 1
    return np.split(np.arange(len(scans)), edges)


def _beams(
    scans: Sequence[Scan], poses: NDArray[np.float64], chunk: NDArray[np.int64], max_range: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.int64]]:
    """Origins ``(M, 2)``, end points ``(M, 2)``, hit flags ``(M,)`` and scan indices
    ``(M,)`` of the used beams.

    A beam is used if it returned (finite, positive range); one longer than ``max_range``
    is cut there and is no hit.
    """
    ranges = np.concatenate([scans[i].ranges_m for i in chunk])
    angles = np.concatenate([scans[i].angles_rad for i in chunk])
    owner = np.repeat(chunk, [len(scans[i].ranges_m) for i in chunk])
    used = np.isfinite(ranges) & (ranges > 0.0)
    r, a, pose = ranges[used], angles[used], poses[owner[used]]
    hit = r <= max_range
    r = np.minimum(r, max_range)
    heading = pose[:, 2] + a
    start = pose[:, :2]
    end = start + r[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    return start, end, hit, owner[used]


def _cast(
    scans: Sequence[Scan],
    poses: NDArray[np.float64],
    chunk: NDArray[np.int64],
    config: MapBuildConfig,
    origin: NDArray[np.float64],
    shape: tuple[int, int],
    scan_indices: bool,
) -> tuple[
    NDArray[np.int64], NDArray[np.int64] | None, NDArray[np.int64], NDArray[np.int64] | None
]:
    """Flat cell indices of the hits and of the passed-through cells of a chunk's beams,
    each with its beam's scan index if ``scan_indices`` (else ``None``): ``(hits,
    hit_scans, misses, miss_scans)``.

    Each beam is sampled every ``1 / SAMPLES_PER_CELL`` of a cell from its origin to its
    end; consecutive samples in one cell count once, the end cell of a hit is not a miss,
    and samples off the grid are dropped.
    """
    res = config.resolution_m
    start, end, hit, owner = _beams(scans, poses, chunk, config.max_range_m)
    step = res / SAMPLES_PER_CELL
    length = np.hypot(*(end - start).T)
    counts = np.floor(length / step).astype(np.int64) + 1
    beam = np.repeat(np.arange(len(start)), counts)
    first = np.cumsum(counts) - counts
    t = (np.arange(counts.sum()) - first[beam]) * step
    unit = (end - start) / np.maximum(length, 1e-12)[:, None]
    xy = start[beam] + t[:, None] * unit[beam]
    cell = _flat_cells(xy, origin, res, shape)
    end_cell = _flat_cells(end, origin, res, shape)
    repeat = np.zeros(len(cell), bool)
    repeat[1:] = (beam[1:] == beam[:-1]) & (cell[1:] == cell[:-1])
    miss = (cell >= 0) & ~repeat & ~(hit[beam] & (cell == end_cell[beam]))
    is_hit = hit & (end_cell >= 0)
    if not scan_indices:
        return end_cell[is_hit], None, cell[miss], None
    return end_cell[is_hit], owner[is_hit], cell[miss], owner[beam[miss]]


def _flat_cells(
    xy: NDArray[np.float64], origin: NDArray[np.float64], res: float, shape: tuple[int, int]
) -> NDArray[np.int64]:
    """Flat indices ``iy * W + ix`` of the cells holding points; -1 off the grid."""
    h, w = shape
    ij = np.floor((xy - origin[:2]) / res).astype(np.int64)
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    return np.where(inside, ij[:, 1] * w + ij[:, 0], -1)
