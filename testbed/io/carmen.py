"""Raw CARMEN laser logs as replay inputs: scans with the robot's odometry.

A raw log (``.log`` / ``.clf``, plain, ``.gz`` or ``.bz2``; :func:`worlds.carmen.open_log`)
holds, one message per line (:mod:`worlds.carmen` parses the fields)::

    FLASER n r_1 ... r_n x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp
    RLASER   (the same, for a rear laser)
    ODOM x y theta tv rv accel ipc_timestamp host logger_timestamp
    ROBOTLASER1 type start_angle fov angular_res max_range accuracy remission_mode
        n r_1 ... r_n m e_1 ... e_m laser_x laser_y laser_theta robot_x robot_y robot_theta
        tv rv forward_safety side_safety turn_axis ipc_timestamp host logger_timestamp
    PARAM robot_frontlaser_offset value ...

In raw logs the poses are the robot's raw odometry (they drift), time stamps the IPC
time. :func:`read_log` reads one laser (``FLASER`` or ``RLASER``; ``ROBOTLASER1`` when
the log has neither): its scans, and as odometry every ``ODOM`` pose and every scan's
odometry pose, merged in stamp order. ``FLASER`` / ``RLASER`` beams span 180 degrees,
right to left, from -pi/2 to +pi/2 inclusive (:data:`worlds.carmen.FOV_RAD`);
``ROBOTLASER1`` states its start angle and step. No-return codes (the log's largest
reading, :func:`worlds.carmen.no_return_limit`) become ``inf``.

The lidar's mount: ``FLASER`` at ``(robot_frontlaser_offset, 0, 0)``, ``RLASER`` at
``(robot_rearlaser_offset, 0, pi)`` (the sign of the rear offset as CARMEN's front one;
unchecked, the shipped logs have 0), ``ROBOTLASER1`` the laser pose in the robot pose's
frame of its first line.
"""

from __future__ import annotations

import math
from dataclasses import replace as replaced
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from testbed.experiments.spec import ExperimentConfig
from testbed.io.replay import Recorded, Replay, replay, with_mount
from worlds.carmen import FOV_RAD, no_return_limit, numbers, odom, open_log, stamp_at
from worlds.errors import InputError
from worlds.grid import load_map
from worlds.lidar import Scan
from worlds.se2 import relative

# File names a CARMEN log goes by (before an optional .gz / .bz2).
LOG_SUFFIXES = (".log", ".clf")
# ROBOTLASER1 fields before the ranges: type start_angle fov angular_res max_range
# accuracy remission_mode n.
_ROBOTLASER_HEAD = 8
# ROBOTLASER1 fields after the remissions: laser pose, robot pose, tv rv, three safety
# fields; then the timestamp.
_ROBOTLASER_TAIL = 11
# ODOM: x y theta tv rv accel, then the timestamp.
_ODOM_STAMP_AT = 7

# The PARAMs read: the lasers' forward offsets (m).
_OFFSETS = ("robot_frontlaser_offset", "robot_rearlaser_offset")


def is_log(path: str | Path) -> bool:
    """Whether ``path`` names a CARMEN log (``.log`` / ``.clf``, maybe ``.gz`` / ``.bz2``)."""
    name = Path(path).name.lower().removesuffix(".gz").removesuffix(".bz2")
    return name.endswith(LOG_SUFFIXES)


def _flaser(tokens: list[str], path: Path, line_no: int) -> tuple:
    """A FLASER / RLASER line: ranges, angles, odometry pose, stamp."""
    try:
        n = int(tokens[1])
    except (IndexError, ValueError):
        n = -1
    if n < 1 or len(tokens) < 2 + n + 6:
        raise InputError(
            f"{tokens[0]} needs n, n ranges and two poses",
            source=path,
            field=f"line {line_no}",
            hint=f"expected '{tokens[0]} n r_1 ... r_n x y theta odom_x odom_y odom_theta ...'",
        )
    ranges = numbers(tokens[2 : 2 + n], path, line_no, "range")
    pose = numbers(tokens[5 + n : 8 + n], path, line_no, "odometry")
    angles = np.linspace(-FOV_RAD / 2.0, FOV_RAD / 2.0, n)
    return ranges, angles, pose, stamp_at(tokens, 8 + n, path, line_no)


def _robotlaser(tokens: list[str], path: Path, line_no: int) -> tuple:
    """A ROBOTLASER1 line: ranges, angles, robot pose, stamp, and the laser's mount."""
    try:
        head = numbers(tokens[1:_ROBOTLASER_HEAD], path, line_no, "laser parameter")
        n = int(tokens[_ROBOTLASER_HEAD])
        m = int(tokens[_ROBOTLASER_HEAD + 1 + n])
    except (IndexError, ValueError):
        n = m = -1
    end = _ROBOTLASER_HEAD + 2 + n + m + _ROBOTLASER_TAIL
    if n < 1 or m < 0 or len(tokens) < end:
        raise InputError(
            "ROBOTLASER1 is truncated or its counts are wrong",
            source=path,
            field=f"line {line_no}",
            hint="expected 'ROBOTLASER1 type start fov res max acc mode n r.. m e.. poses ...'",
        )
    ranges = numbers(
        tokens[_ROBOTLASER_HEAD + 1 : _ROBOTLASER_HEAD + 1 + n], path, line_no, "range"
    )
    at = _ROBOTLASER_HEAD + 2 + n + m
    laser = numbers(tokens[at : at + 3], path, line_no, "laser pose")
    robot = numbers(tokens[at + 3 : at + 6], path, line_no, "robot pose")
    angles = head[1] + head[3] * np.arange(n)
    return ranges, angles, robot, stamp_at(tokens, end, path, line_no), relative(robot, laser)


def read_log(path: str | Path, max_range_m: float | None = None) -> Recorded:
    """A raw CARMEN log's scans and odometry as a replay input.

    Args:
        path: The log.
        max_range_m: Readings at or beyond this are no-returns; ``None`` detects the log's
            code (:func:`worlds.carmen.no_return_limit`).

    Raises:
        InputError: A missing or unreadable file, a malformed line, a log without laser
            lines, or one whose scans have no odometry.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", source=path, hint="check the path")
    # Per laser type, its lines: (ranges, angles, odometry pose, stamp[, mount]).
    lasers: dict[str, list[tuple]] = {"FLASER": [], "RLASER": [], "ROBOTLASER1": []}
    odometry: list[tuple[float, NDArray[np.float64]]] = []
    params: dict[str, float] = {}
    try:
        with open_log(path) as f:
            for line_no, line in enumerate(f, start=1):
                tokens = line.split()
                if not tokens or tokens[0].startswith("#"):
                    continue
                kind = tokens[0]
                if kind in ("FLASER", "RLASER"):
                    lasers[kind].append(_flaser(tokens, path, line_no))
                elif kind == "ROBOTLASER1":
                    lasers[kind].append(_robotlaser(tokens, path, line_no))
                elif kind == "ODOM":
                    pose = odom(tokens, path, line_no)
                    odometry.append((stamp_at(tokens, _ODOM_STAMP_AT, path, line_no), pose))
                elif kind == "PARAM" and len(tokens) >= 3 and tokens[1] in _OFFSETS:
                    params[tokens[1]] = float(numbers(tokens[2:3], path, line_no, "offset")[0])
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the log ({exc})", source=path) from None
    kind = next((k for k in ("FLASER", "RLASER", "ROBOTLASER1") if lasers[k]), None)
    if kind is None:
        if odometry:
            raise InputError(
                "the log has odometry but no FLASER, RLASER or ROBOTLASER1 scans", source=path
            )
        raise InputError(
            "no laser scans with odometry (FLASER, RLASER, ROBOTLASER1 with ODOM)",
            source=path,
            hint="replay needs a raw log with odometry; a log of bare RAWLASER lines has none",
        )
    return _recorded(path, kind, lasers[kind], odometry, params, max_range_m)


def _recorded(
    path: Path,
    kind: str,
    lines: list[tuple],
    odometry: list[tuple[float, NDArray[np.float64]]],
    params: dict[str, float],
    max_range_m: float | None,
) -> Recorded:
    """The :class:`Recorded` of one laser's lines (:func:`_flaser`, :func:`_robotlaser`)
    and the log's ``(stamp, pose)`` odometry."""
    limit = no_return_limit(np.concatenate([line[0] for line in lines]), max_range_m)
    scans = tuple(Scan(np.where(r >= limit, np.inf, r), a, stamp_s=t) for r, a, _p, t, *_ in lines)
    stamps = [t for _r, _a, _p, t, *_ in lines] + [t for t, _ in odometry]
    poses = [p for _r, _a, p, _t, *_ in lines] + [p for _, p in odometry]
    order = np.argsort(stamps, kind="stable")
    if kind == "FLASER":
        mount = np.array([params.get("robot_frontlaser_offset", 0.0), 0.0, 0.0])
    elif kind == "RLASER":
        mount = np.array([params.get("robot_rearlaser_offset", 0.0), 0.0, math.pi])
    else:
        mount = lines[0][4]
    scans = tuple(sorted(scans, key=lambda s: s.stamp_s))
    return Recorded(
        source=path,
        scans=scans,
        odom_t_s=np.asarray(stamps, dtype=float)[order],
        odom=np.asarray(poses, dtype=float).reshape(-1, 3)[order],
        mount=mount,
        duration_s=scans[-1].stamp_s - scans[0].stamp_s,
    )


def replay_log(
    log: str | Path,
    config: ExperimentConfig,
    out_dir: str | Path,
    map_yaml: str | Path,
    initial_pose: ArrayLike | None = None,
    mount: ArrayLike | None = None,
    find_start: bool = False,
    relations: str | Path | None = None,
) -> Replay:
    """Run the spec's localiser on a raw CARMEN log (:func:`read_log`) in a map.

    Args:
        log: The log.
        config: As :func:`testbed.io.replay.replay` reads it.
        out_dir: Results folder.
        map_yaml: The map.
        initial_pose: ``(3,)`` start pose in the map; else ``find_start``.
        mount: ``(3,)`` the lidar's pose on the robot, overriding the log's.
        find_start: Find the start by global localisation.
        relations: The log's ``.relations`` file, for their metric.

    Raises:
        InputError: A bad log, no map, no start, a bad relations file.
    """
    map_path = Path(map_yaml)
    if not map_path.is_file():
        raise InputError(f"no map at {map_path}", field="--map", hint="give the map YAML")
    grid = load_map(map_path)
    data = read_log(log)
    config = with_mount(replaced(config, world=str(map_path)), data, mount)
    return replay(data, config, grid, out_dir, initial_pose, find_start, relations)
