"""Reader for CARMEN laser logs (``FLASER`` and ``ODOM`` lines), as in ``shared/data/laser``.

Plain text, ``.gz`` or ``.bz2`` (:func:`open_log`). This module reads the SLAM-corrected
logs (scans with their corrected poses, for maps); ``testbed.io.carmen`` reads raw logs
(scans with their odometry, for replay) with the same line parsers.

One message per line, space separated; ``#`` lines are comments; other message types
(``PARAM``, ``NEFF``, ...) are skipped::

    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp
    ODOM x y theta tv rv accel ipc_timestamp host logger_timestamp

In the SLAM-corrected logs ``x y theta`` of a ``FLASER`` line is the corrected pose of the
scan. The ``n`` beams span 180 degrees centred on the heading, right to left, spread evenly
from -pi/2 to +pi/2 inclusive. A no-return is reported as a large code (about 81.9 m or
50 to 51.2 m, depending on the sensor mode): readings within :data:`NO_RETURN_BAND_M` of
the log's largest reading become ``inf``.

``ODOM`` lines are re-anchored to the corrected pose right after each scan, so the log
yields the odometry increment between consecutive scans but not the raw odometry path.
"""

from __future__ import annotations

import bz2
import gzip
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray

from worlds.errors import InputError
from worlds.lidar import Scan
from worlds.se2 import relative

# The logs' beams cover a half circle centred on the heading (SICK LMS, 180 degrees).
FOV_RAD = np.pi
# Readings this close to a log's largest reading are no-return codes: the codes vary
# within one log (81.83 / 81.91 m, or 50.0 to 51.16 m) but stay inside 1.5 m.
NO_RETURN_BAND_M = 1.5
# FLASER fields after the ranges: x y theta odom_x odom_y odom_theta (the timestamps,
# host and logger time that follow are optional here).
_FLASER_POSE_FIELDS = 6
# ODOM fields read: x y theta tv rv accel, then the timestamp if present.
_ODOM_FIELDS = 6


@dataclass(frozen=True, eq=False)
class CarmenLog:
    """The scans of one CARMEN log with their corrected poses.

    Args:
        name: The file's name without ``.log`` / ``.gz``.
        scans: One :class:`Scan` per ``FLASER`` line, ``pose_world`` the corrected pose
            (world frame, m and rad), ``stamp_s`` the line's IPC timestamp.
        max_range_m: Readings at or beyond this were turned into no-returns (``inf``).
        odom_delta: ``(K - 1, 3)`` odometry increment from scan ``k`` to ``k + 1`` in the
            frame of scan ``k``; NaN rows where the log has no ``ODOM`` line in between.
    """

    name: str
    scans: tuple[Scan, ...]
    max_range_m: float
    odom_delta: NDArray[np.float64]

    def poses(self) -> NDArray[np.float64]:
        """``(K, 3)`` corrected scan poses, world frame."""
        return np.array([s.pose_world for s in self.scans]).reshape(-1, 3)

    def __len__(self) -> int:
        return len(self.scans)


def open_log(path: Path) -> IO[str]:
    """The log as text: ``.gz`` and ``.bz2`` decompressed, anything else read as it is."""
    if path.suffix == ".gz":
        return gzip.open(path, "rt")
    if path.suffix == ".bz2":
        return bz2.open(path, "rt")
    return open(path)


def no_return_limit(ranges: NDArray[np.float64], max_range_m: float | None) -> float:
    """Readings at or beyond this are no-returns: ``max_range_m``, or when ``None`` the
    log's largest reading less :data:`NO_RETURN_BAND_M` (its no-return code)."""
    return ranges.max() - NO_RETURN_BAND_M if max_range_m is None else float(max_range_m)


def numbers(tokens: list[str], path: Path, line_no: int, what: str) -> NDArray[np.float64]:
    """Parse tokens as finite floats, or fail naming the file and the line."""
    try:
        values = np.array(tokens, dtype=float)
    except ValueError:
        raise InputError(
            f"non-numeric {what}", source=path, field=f"line {line_no}", hint="fix or drop the line"
        ) from None
    if not np.all(np.isfinite(values)):
        raise InputError(
            f"NaN or infinite {what}", source=path, field=f"line {line_no}", hint="fix the line"
        )
    return values


def flaser(tokens: list[str], path: Path, line_no: int) -> tuple[NDArray, NDArray, float]:
    """One FLASER line: ranges ``(n,)``, corrected pose ``(3,)``, timestamp (s)."""
    try:
        n = int(tokens[1])
    except (IndexError, ValueError):
        raise InputError(
            "FLASER needs the beam count after the keyword",
            source=path,
            field=f"line {line_no}",
            hint="expected 'FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ...'",
        ) from None
    if n < 1 or len(tokens) < 2 + n + _FLASER_POSE_FIELDS:
        raise InputError(
            f"FLASER with {n} beams needs at least {2 + n + _FLASER_POSE_FIELDS} fields, "
            f"got {len(tokens)}",
            source=path,
            field=f"line {line_no}",
            hint="the line is truncated or its beam count is wrong",
        )
    ranges = numbers(tokens[2 : 2 + n], path, line_no, "range")
    if np.any(ranges < 0.0):
        raise InputError("negative range", source=path, field=f"line {line_no}")
    pose = numbers(tokens[2 + n : 5 + n], path, line_no, "pose")
    stamp = stamp_at(tokens, 2 + n + _FLASER_POSE_FIELDS, path, line_no)
    return ranges, pose, stamp


def stamp_at(tokens: list[str], at: int, path: Path, line_no: int) -> float:
    """The timestamp at ``tokens[at]``, or 0 when the line ends before it."""
    if len(tokens) <= at:
        return 0.0
    return float(numbers(tokens[at : at + 1], path, line_no, "timestamp")[0])


def odom(tokens: list[str], path: Path, line_no: int) -> NDArray[np.float64]:
    """One ODOM line: the odometry pose ``(3,)``."""
    if len(tokens) < 1 + _ODOM_FIELDS:
        raise InputError(
            f"ODOM needs at least {1 + _ODOM_FIELDS} fields, got {len(tokens)}",
            source=path,
            field=f"line {line_no}",
            hint="expected 'ODOM x y theta tv rv accel ...'",
        )
    return numbers(tokens[1 : 1 + _ODOM_FIELDS], path, line_no, "odometry")[:3]


def read_carmen(path: str | Path, max_range_m: float | None = None) -> CarmenLog:
    """Read a CARMEN log (plain text, ``.gz`` or ``.bz2``) into scans with corrected poses.

    Args:
        path: The log file.
        max_range_m: Readings at or beyond this become no-returns (``inf``). ``None``
            detects the log's no-return code: its largest reading minus
            :data:`NO_RETURN_BAND_M`.

    Returns:
        The log's scans in file order, and the odometry increments between them.

    Raises:
        InputError: A missing or unreadable file, a log without ``FLASER`` lines, or a
            malformed ``FLASER`` / ``ODOM`` line (named by its 1-based line number).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", source=path, hint="check the path")
    ranges: list[NDArray[np.float64]] = []
    poses: list[NDArray[np.float64]] = []
    stamps: list[float] = []
    # Odometry pose right after scan k (the re-anchor) and the last one before scan k + 1.
    odom_after: list[NDArray[np.float64] | None] = []
    odom_last: NDArray[np.float64] | None = None
    odom_before: list[NDArray[np.float64] | None] = []
    try:
        with open_log(path) as f:
            for line_no, line in enumerate(f, start=1):
                tokens = line.split()
                if not tokens or tokens[0].startswith("#"):
                    continue
                if tokens[0] == "FLASER":
                    r, pose, stamp = flaser(tokens, path, line_no)
                    ranges.append(r)
                    poses.append(pose)
                    stamps.append(stamp)
                    odom_before.append(odom_last)
                    odom_after.append(None)
                    odom_last = None
                elif tokens[0] == "ODOM":
                    pose = odom(tokens, path, line_no)
                    if odom_after and odom_after[-1] is None:
                        odom_after[-1] = pose
                    odom_last = pose
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the log ({exc})", source=path) from None
    if not ranges:
        raise InputError("no FLASER lines", source=path, hint="is this a CARMEN laser log?")
    all_ranges = np.concatenate(ranges)
    limit = no_return_limit(all_ranges, max_range_m)
    scans = tuple(
        Scan(
            ranges_m=np.where(r >= limit, np.inf, r),
            angles_rad=np.linspace(-FOV_RAD / 2.0, FOV_RAD / 2.0, len(r)),
            pose_world=pose,
            stamp_s=stamp,
        )
        for r, pose, stamp in zip(ranges, poses, stamps, strict=True)
    )
    return CarmenLog(
        name=log_name(path),
        scans=scans,
        max_range_m=float(limit),
        odom_delta=_odometry_increments(odom_after[:-1], odom_before[1:]),
    )


def log_name(path: Path) -> str:
    """The log's file name without ``.gz`` / ``.bz2`` and ``.log`` / ``.clf``."""
    name = path.name.removesuffix(".gz").removesuffix(".bz2")
    return name.removesuffix(".log").removesuffix(".clf")


def _odometry_increments(
    after: list[NDArray[np.float64] | None], before: list[NDArray[np.float64] | None]
) -> NDArray[np.float64]:
    """``(K - 1, 3)`` relative poses ``after[k]^-1 * before[k]``; NaN where one is missing."""
    out = np.full((len(after), 3), np.nan)
    have = [a is not None and b is not None for a, b in zip(after, before, strict=True)]
    if any(have):
        a = np.array([p for p, ok in zip(after, have, strict=True) if ok])
        b = np.array([p for p, ok in zip(before, have, strict=True) if ok])
        out[np.array(have)] = relative(a, b)
    return out
