"""Trajectory error metrics (APE, RPE) and TUM trajectory files, following evo's conventions.

The definitions are those of evo (``MichaelGrupp/evo``, ``evo/core/metrics.py``) reduced
to SE(2): a pose is ``(x, y, yaw)`` in metres and radians, ground truth and estimate are
``(N, 3)`` arrays of poses in the same **map frame**, and row ``i`` of one belongs to row
``i`` of the other (already associated by time). Nothing is aligned: localisation runs
share the map frame with ground truth, and an alignment would hide a constant bias.

- :func:`ape`: evo ``APE`` with ``PoseRelation.translation_part`` and
  ``PoseRelation.rotation_angle_rad``, no ``-a``/``-as``.
- :func:`rpe_per_metre`: evo ``RPE`` with ``--delta 1 --delta_unit m`` (consecutive
  pairs, not ``--all_pairs``), pairs picked on the ground-truth path
  (``--pairs_from_reference``).
- :func:`statistics`: evo's ``rmse, mean, median, std, min, max, sse``.
- :func:`write_tum` / :func:`read_tum`: ``timestamp tx ty tz qx qy qz qw``, one pose a line.

Everything here is pure numpy except the two file functions; inputs are never edited.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError
from worlds.records import frozen_array
from worlds.se2 import relative, segment_lengths, wrap_angle

# Field names used in errors about the two trajectories.
GROUNDTRUTH = "groundtruth"
ESTIMATE = "estimate"

# Values on one TUM line: timestamp tx ty tz qx qy qz qw.
TUM_COLUMNS = 8
TUM_HEADER = "# timestamp tx ty tz qx qy qz qw"

# A quaternion this short cannot be normalised into a rotation.
MIN_QUATERNION_NORM = 1e-9


@dataclass(frozen=True)
class Stats:
    """Summary statistics of one error array, with evo's names and definitions.

    ``std`` is the population standard deviation (``numpy.std``, ``ddof=0``) and ``sse``
    the sum of squared errors, as in evo's ``PE.get_statistic``. Units are those of the
    errors summarised.
    """

    rmse: float
    mean: float
    median: float
    std: float
    min: float
    max: float
    sse: float

    def to_dict(self) -> dict[str, float]:
        """The statistics keyed as evo keys them (``rmse``, ``mean``, ... ``sse``)."""
        return {
            "rmse": self.rmse,
            "mean": self.mean,
            "median": self.median,
            "std": self.std,
            "min": self.min,
            "max": self.max,
            "sse": self.sse,
        }


def statistics(errors: ArrayLike) -> Stats:
    """Summarise an error array the way evo does.

    Args:
        errors: ``(M,)`` errors (any unit), M >= 1, all finite.

    Returns:
        The :class:`Stats` of ``errors``, in the same unit.

    Raises:
        InputError: ``errors`` is empty, not one-dimensional, or not finite.
    """
    e = np.asarray(errors, dtype=float)
    if e.ndim != 1 or e.size == 0:
        raise InputError(
            f"need a non-empty 1-D error array, got shape {e.shape}",
            field="errors",
        )
    if not np.all(np.isfinite(e)):
        raise InputError("NaN or infinite error value", field="errors")
    squared = e * e
    return Stats(
        rmse=math.sqrt(float(np.mean(squared))),
        mean=float(np.mean(e)),
        median=float(np.median(e)),
        std=float(np.std(e)),
        min=float(np.min(e)),
        max=float(np.max(e)),
        sse=float(np.sum(squared)),
    )


class _ErrorStats:
    """``stats()`` for records holding ``translation_m`` and ``heading_rad`` arrays."""

    translation_m: NDArray[np.float64]
    heading_rad: NDArray[np.float64]

    def stats(self) -> dict[str, Stats]:
        """Statistics of each error, keyed ``translation_m`` and ``heading_rad``."""
        return {
            "translation_m": statistics(self.translation_m),
            "heading_rad": statistics(self.heading_rad),
        }


@dataclass(frozen=True)
class ApeResult(_ErrorStats):
    """Absolute pose error, one value per pose.

    Attributes:
        translation_m: ``(N,)`` position error ``||t_gt,i - t_est,i||`` in metres.
        heading_rad: ``(N,)`` heading error ``|wrap(yaw_est,i - yaw_gt,i)|`` in radians,
            in ``[0, pi]``.
    """

    translation_m: NDArray[np.float64]
    heading_rad: NDArray[np.float64]


@dataclass(frozen=True)
class RpeResult(_ErrorStats):
    """Relative pose error, one value per pose pair ``(i, j)``.

    Attributes:
        pairs: ``(M, 2)`` int index pairs ``(i, j)``, consecutive: ``pairs[k, 1] ==
            pairs[k + 1, 0]``.
        path_m: ``(M,)`` ground-truth path length from ``i`` to ``j`` in metres
            (``>= delta_m``; divide by it for a drift rate).
        translation_m: ``(M,)`` ``||t_E||`` in metres.
        heading_rad: ``(M,)`` ``|yaw_E|`` in radians, in ``[0, pi]``.
    """

    pairs: NDArray[np.int64]
    path_m: NDArray[np.float64]
    translation_m: NDArray[np.float64]
    heading_rad: NDArray[np.float64]


def _check_pair(gt: ArrayLike, est: ArrayLike) -> tuple[NDArray, NDArray]:
    """Validate two associated trajectories: both ``(N, 3)``, same N >= 1, finite."""
    checked = []
    for name, value in ((GROUNDTRUTH, gt), (ESTIMATE, est)):
        p = np.asarray(value, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
            raise InputError(
                f"need an (N, 3) array of (x, y, yaw) poses with N >= 1, got shape {p.shape}",
                field=name,
            )
        if not np.all(np.isfinite(p)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(p), axis=1))[0])
            raise InputError(f"NaN or infinite value in pose {bad}", field=name)
        checked.append(p)
    g, e = checked
    if g.shape != e.shape:
        raise InputError(
            f"{GROUNDTRUTH} has {g.shape[0]} poses but {ESTIMATE} has {e.shape[0]}",
            field=ESTIMATE,
            hint="associate the trajectories by timestamp first",
        )
    return g, e


def ape(gt: ArrayLike, est: ArrayLike) -> ApeResult:
    """Absolute pose error of an estimate against ground truth, without alignment.

    evo's APE is ``E_i = P_gt,i^-1 P_est,i``; its ``translation_part`` ``||t(E_i)||``
    equals ``||t_est,i - t_gt,i||`` (a rotation keeps lengths) and its
    ``rotation_angle_rad`` is, in SE(2), ``|wrap(yaw_est,i - yaw_gt,i)|``.

    Args:
        gt: ``(N, 3)`` ground-truth poses ``(x_m, y_m, yaw_rad)`` in the map frame.
        est: ``(N, 3)`` estimated poses in the same frame, row ``i`` at the time of
            ``gt[i]``.

    Returns:
        Per-pose translation (m) and heading (rad) errors.

    Raises:
        InputError: a shape is wrong, the lengths differ, or a value is not finite
            (field ``groundtruth`` or ``estimate``).
    """
    g, e = _check_pair(gt, est)
    translation = np.hypot(e[:, 0] - g[:, 0], e[:, 1] - g[:, 1])
    heading = np.abs(wrap_angle(e[:, 2] - g[:, 2]))
    return ApeResult(translation_m=frozen_array(translation), heading_rad=frozen_array(heading))


def path_pairs(positions_m: NDArray[np.float64], delta_m: float) -> tuple[NDArray, NDArray]:
    """Consecutive index pairs that are each at least ``delta_m`` apart along a path.

    This is evo's ``filters.filter_pairs_by_path(poses, delta, all_pairs=False)``: start
    at index 0; walk forward summing step lengths ``||p_k - p_(k-1)||`` in order; the
    first index ``j`` where the sum reaches ``delta_m`` (``>=``) closes the pair
    ``(i, j)``; the sum restarts at 0 and ``j`` opens the next pair. The tail after the
    last pair, shorter than ``delta_m``, is dropped. Pairs do not overlap, so ``M`` is
    about path length / ``delta_m``. Steps are summed one by one, as evo does, so the
    pairs agree with evo's even where a sum lands on ``delta_m`` up to rounding.

    Args:
        positions_m: ``(N, 2)`` positions in metres.
        delta_m: path length per pair in metres, > 0.

    Returns:
        ``(M, 2)`` int pairs and ``(M,)`` path lengths in metres (M may be 0).
    """
    steps = segment_lengths(positions_m).tolist()
    ids = [0]
    lengths = []
    current = 0.0
    for k, step in enumerate(steps, start=1):
        current += step
        if current >= delta_m:
            ids.append(k)
            lengths.append(current)
            current = 0.0
    starts_ends = np.array(ids, dtype=np.int64)
    pairs = np.column_stack([starts_ends[:-1], starts_ends[1:]])
    return pairs, np.array(lengths, dtype=float)


def rpe_per_metre(gt: ArrayLike, est: ArrayLike, delta_m: float = 1.0) -> RpeResult:
    """Relative pose error over consecutive stretches of ``delta_m`` metres of ground truth.

    Matches ``evo_rpe ... --delta 1 --delta_unit m --pairs_from_reference`` (no
    ``--all_pairs``, no alignment). Pairs ``(i, j)`` come from :func:`path_pairs` on the
    ground-truth positions: ``j`` is the first index after ``i`` whose travelled
    ground-truth path from ``i`` is ``>= delta_m``, and the next pair starts at ``j``.
    Note that evo's own default (without ``--pairs_from_reference``) measures the path
    on the *estimate*; the ground truth is used here so that every estimator is
    scored on the same pairs.

    For each pair the error is ``E = (gt_i^-1 gt_j)^-1 (est_i^-1 est_j)`` (TUM RGB-D /
    evo ``RPE.rpe_base``); the errors are ``||t_E||`` (``translation_part``) and
    ``|yaw_E|`` (``rotation_angle_rad``). Neither is divided by the path length: with
    ``delta_m = 1`` they are per metre, else divide by ``path_m``.

    Args:
        gt: ``(N, 3)`` ground-truth poses ``(x_m, y_m, yaw_rad)`` in the map frame.
        est: ``(N, 3)`` estimated poses, associated row by row with ``gt``.
        delta_m: ground-truth path length per pair in metres, > 0.

    Returns:
        The pairs, their path lengths and per-pair errors.

    Raises:
        InputError: bad trajectories (field ``groundtruth``/``estimate``), a bad
            ``delta_m``, or a ground-truth path shorter than ``delta_m`` (no pair at all;
            evo raises too).
    """
    g, e = _check_pair(gt, est)
    if not (math.isfinite(delta_m) and delta_m > 0.0):
        raise InputError(f"must be a positive number of metres, got {delta_m}", field="delta_m")
    pairs, path = path_pairs(g[:, :2], delta_m)
    if len(pairs) == 0:
        raise InputError(
            f"the ground-truth path is shorter than delta_m = {delta_m} m, so there is no pair",
            field="delta_m",
            hint="use a smaller delta_m or a longer run",
        )
    pairs.setflags(write=False)
    i, j = pairs[:, 0], pairs[:, 1]
    err = relative(relative(g[i], g[j]), relative(e[i], e[j]))
    return RpeResult(
        pairs=pairs,
        path_m=frozen_array(path),
        translation_m=frozen_array(np.hypot(err[:, 0], err[:, 1])),
        heading_rad=frozen_array(np.abs(err[:, 2])),
    )


def write_tum(path: str | Path, stamps_s: ArrayLike, poses: ArrayLike) -> Path:
    """Write a trajectory as a TUM file: ``timestamp tx ty tz qx qy qz qw`` per line.

    ``z`` is 0 and the yaw becomes the quaternion ``(0, 0, sin(yaw/2), cos(yaw/2))``
    about z. Every number is written with Python's shortest round-trip ``repr``, so
    :func:`read_tum` gives back the stamps and positions bit for bit and the yaw to
    about 1e-16 rad. The first line is a ``#`` comment naming the columns; evo skips it.

    Args:
        path: file to write (parent folders must exist).
        stamps_s: ``(N,)`` timestamps in seconds.
        poses: ``(N, 3)`` poses ``(x_m, y_m, yaw_rad)``.

    Returns:
        ``path`` as a :class:`Path`.

    Raises:
        InputError: shapes do not match or a value is not finite.
    """
    path = Path(path)
    t = np.asarray(stamps_s, dtype=float)
    p = np.asarray(poses, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
        raise InputError(f"need an (N, 3) array with N >= 1, got shape {p.shape}", field="poses")
    if t.shape != (p.shape[0],):
        raise InputError(
            f"need one stamp per pose, shape ({p.shape[0]},), got {t.shape}", field="stamps_s"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise InputError("NaN or infinite value", field="poses")
    half = p[:, 2] / 2.0
    zeros = np.zeros(len(p))
    rows = np.column_stack([t, p[:, 0], p[:, 1], zeros, zeros, zeros, np.sin(half), np.cos(half)])
    lines = [TUM_HEADER] + [" ".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def yaw_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    """Yaw (rad, about z) of a unit quaternion: ``atan2(2(qw qz + qx qy), 1 - 2(qy^2 + qz^2))``.

    This is the z angle of the z-y-x (yaw-pitch-roll) Euler decomposition, so a full 3D
    orientation is projected onto the plane.
    """
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def read_tum(path: str | Path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Read a TUM trajectory file into stamps and SE(2) poses.

    Blank lines and lines starting with ``#`` are skipped. Every other line needs exactly
    eight whitespace-separated numbers ``timestamp tx ty tz qx qy qz qw``. ``tz`` is
    dropped; the quaternion is normalised and reduced to its yaw with
    :func:`yaw_from_quaternion` (roll and pitch are dropped).

    Args:
        path: the TUM file.

    Returns:
        ``(N,)`` stamps in seconds and ``(N, 3)`` poses ``(x_m, y_m, yaw_rad)``, yaw in
        ``(-pi, pi]``.

    Raises:
        InputError: the file is missing or empty, or a line is malformed; the message
            names the file and the 1-based line number.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", source=path, hint="check the path")
    stamps: list[float] = []
    poses: list[tuple[float, float, float]] = []
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        fields = text.split()
        if len(fields) != TUM_COLUMNS:
            raise InputError(
                f"line {lineno}: expected {TUM_COLUMNS} values "
                f"(timestamp tx ty tz qx qy qz qw), got {len(fields)}",
                source=path,
            )
        try:
            t, x, y, _z, qx, qy, qz, qw = (float(f) for f in fields)
        except ValueError:
            raise InputError(f"line {lineno}: not a number in {text!r}", source=path) from None
        if not all(math.isfinite(v) for v in (t, x, y, _z, qx, qy, qz, qw)):
            raise InputError(f"line {lineno}: NaN or infinite value", source=path)
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if norm < MIN_QUATERNION_NORM:
            raise InputError(f"line {lineno}: quaternion has zero length", source=path)
        yaw = yaw_from_quaternion(qx / norm, qy / norm, qz / norm, qw / norm)
        stamps.append(t)
        poses.append((x, y, yaw))
    if not poses:
        raise InputError("no poses in the file", source=path, hint="is it a TUM trajectory?")
    out = np.array(poses)
    # atan2 can return exactly -pi; the rest of the code base keeps yaw in (-pi, pi].
    out[:, 2] = wrap_angle(out[:, 2])
    return np.array(stamps), out


def travelled(pose_true: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(T,)`` ground-truth distance travelled up to each row (m)."""
    return np.r_[0.0, np.cumsum(segment_lengths(pose_true))]
