"""Read people's trajectories from files: ETH/UCY-style frame files and THÖR-style CSVs.

One reader, :func:`read_tracks`, for any table with one row per person per time step. The
columns are named by a *column map* (a tuple of names, one per column, left to right):

- ``frame`` or ``time``: when (one of them). A frame counts ``frame_period_s`` seconds
  (the UCY files of Trajectron++ count frames at 25 Hz and annotate every tenth: 0.04 s a
  frame); a time counts ``time_unit_s`` seconds (ATC's milliseconds: 0.001);
- ``id``: the person;
- ``x``, ``y``: position, in ``length_unit_m`` metres (ATC's millimetres: 0.001);
- ``speed``, ``angle`` (rad), ``vx``, ``vy``: what the file says about velocity; kept as read
  (speeds and velocities in length units per second, as THÖR and ATC give them, scaled by
  ``length_unit_m``), but maps of dynamics
  derive velocity from the positions so that every layout means the same thing;
- ``-`` (or ``z``, ``vz``, ``facing``): a column that is read and dropped.

The layouts of :data:`LAYOUTS` name the public ones. A CSV whose first line is not numeric
is a header: its names are the column map (after :data:`HEADER_ALIASES`). A name outside
:data:`COLUMN_NAMES` is an :class:`~worlds.errors.InputError` naming the file and the
column, as is a missing ``id``/``x``/``y``/time column or a row of the wrong width.

Rows come back as a frozen :class:`Tracks`, sorted by person, then time. The simulator's
actor logs and replayed real people use the same record.
"""

from __future__ import annotations

import csv
import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from worlds.errors import InputError

# Columns a column map may name; ``-`` and the names in DROPPED are read and dropped.
COLUMN_NAMES = frozenset({"frame", "time", "id", "x", "y", "speed", "angle", "vx", "vy"})
DROPPED = frozenset({"-", "z", "vz", "facing"})
# Header spellings seen in public files, to the names above.
HEADER_ALIASES = {
    "timestamp": "time",
    "time_s": "time",
    "t": "time",
    "frame_id": "frame",
    "person_id": "id",
    "agent_id": "id",
    "track_id": "id",
    "pos_x": "x",
    "pos_y": "y",
    "velocity": "speed",
    "motion_angle": "angle",
    "heading": "angle",
    "u": "vx",
    "v": "vy",
    "facing_angle": "facing",
}
# Public layouts (wave3-dynamics.md section 3; the README of ../shared/data/people).
LAYOUTS: dict[str, tuple[str, ...]] = {
    "eth_ucy": ("frame", "id", "x", "y"),
    "obsmat": ("frame", "id", "x", "z", "y", "vx", "vz", "vy"),
    "thor": ("time", "id", "x", "y", "speed", "angle"),
    "atc": ("time", "id", "x", "y", "z", "speed", "angle", "facing"),
}
# Seconds per frame of the UCY/ETH files as Trajectron++ ships them (frames 10 apart are
# 0.4 s apart).
UCY_FRAME_PERIOD_S = 0.04


@dataclass(frozen=True, eq=False)
class Tracks:
    """People's positions over time, one row per person per time step.

    Rows are sorted by ``ids``, then ``t_s``; arrays are read-only.

    Args:
        t_s: ``(N,)`` time (s) on the file's clock.
        ids: ``(N,)`` int64 person id.
        xy_m: ``(N, 2)`` position (m) in the file's world frame.
        speed_mps: ``(N,)`` speed the file gives (m/s), NaN when it gives none.
        angle_rad: ``(N,)`` motion angle the file gives (rad), NaN when it gives none.
        source: Where the rows came from (a path, or a name).
    """

    t_s: NDArray[np.float64]
    ids: NDArray[np.int64]
    xy_m: NDArray[np.float64]
    speed_mps: NDArray[np.float64]
    angle_rad: NDArray[np.float64]
    source: str = ""

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=np.float64).reshape(-1)
        n = t.size
        ids = np.asarray(self.ids).reshape(-1).astype(np.int64)
        xy = np.asarray(self.xy_m, dtype=np.float64).reshape(n, 2)
        speed = np.asarray(self.speed_mps, dtype=np.float64).reshape(n)
        angle = np.asarray(self.angle_rad, dtype=np.float64).reshape(n)
        if ids.size != n:
            raise InputError(f"{ids.size} ids for {n} times", source=self.source, field="ids")
        if not (np.isfinite(t).all() and np.isfinite(xy).all()):
            raise InputError("times and positions must be finite", source=self.source, field="xy_m")
        order = np.lexsort((t, ids))
        for name, a in (("t_s", t), ("ids", ids), ("xy_m", xy), ("speed_mps", speed)):
            a = a[order]
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        angle = angle[order]
        angle.setflags(write=False)
        object.__setattr__(self, "angle_rad", angle)

    @classmethod
    def from_arrays(cls, t_s: NDArray, ids: NDArray, xy_m: NDArray, source: str = "") -> Tracks:
        """Tracks from positions only (the simulator's actor logs)."""
        nan = np.full(np.asarray(t_s).size, np.nan)
        return cls(t_s, ids, xy_m, nan, nan, source)

    def __len__(self) -> int:
        return int(self.t_s.size)

    @property
    def people(self) -> NDArray[np.int64]:
        """The distinct person ids, ascending."""
        return np.unique(self.ids)

    @property
    def span_s(self) -> tuple[float, float]:
        """First and last time (s); ``(0, 0)`` without rows."""
        return (float(self.t_s[0]), float(self.t_s[-1])) if len(self) else (0.0, 0.0)

    @property
    def track_starts(self) -> NDArray[np.bool_]:
        """``(N,)`` whether each row is the first of its person."""
        starts = np.ones(len(self), dtype=bool)
        starts[1:] = self.ids[1:] != self.ids[:-1]
        return starts

    def time_step_s(self) -> float:
        """The median time between one person's consecutive rows (s): the sampling period."""
        gaps = np.diff(self.t_s)[~self.track_starts[1:]]
        gaps = gaps[gaps > 0.0]
        return float(np.median(gaps)) if gaps.size else 0.0


def read_tracks(
    path: str | Path,
    columns: tuple[str, ...] | str | None = None,
    *,
    frame_period_s: float = UCY_FRAME_PERIOD_S,
    time_unit_s: float = 1.0,
    length_unit_m: float = 1.0,
) -> Tracks:
    """Read a trajectory table: whitespace- or comma-separated, one row per person and time.

    Args:
        path: The file. ``.csv`` files are comma-separated, others whitespace-separated.
        columns: A column map (names, one per column), a :data:`LAYOUTS` key, or ``None``:
            the file's header line if it has one, else ``eth_ucy`` for whitespace files and
            ``thor`` for CSVs (with its speed and angle columns optional).
        frame_period_s: Seconds per frame, for a ``frame`` column.
        time_unit_s: Seconds per unit of a ``time`` column.
        length_unit_m: Metres per unit of positions and of speeds (units per second).

    Raises:
        InputError: Naming the file and the column: unknown column names, a missing
            ``id``/``x``/``y`` or time column, rows of the wrong width, non-numbers.
    """
    path = Path(path)
    for name, value in (
        ("frame_period_s", frame_period_s),
        ("time_unit_s", time_unit_s),
        ("length_unit_m", length_unit_m),
    ):
        if not (np.isfinite(value) and value > 0.0):
            raise InputError(f"must be a positive number, got {value!r}", field=name)
    if not path.is_file():
        raise InputError("no such file", source=path, hint="give a trajectory file")
    head = _rows(path, limit=2)
    header = None
    if head and not _numeric(head[0][0]):
        header = tuple(HEADER_ALIASES.get(c.strip().lower(), c.strip().lower()) for c in head[0])
        head = head[1:]
    names = _column_map(path, columns, header, len(head[0]) if head else None)
    table = _numbers(path, header is not None, len(names))
    col = {name: table[:, i] for i, name in enumerate(names) if name in COLUMN_NAMES}
    t = col["frame"] * frame_period_s if "frame" in col else col["time"] * time_unit_s
    ids = col["id"]
    if not np.array_equal(ids, np.round(ids)):
        raise InputError("person ids must be whole numbers", source=path, field="id")
    nan = np.full(t.size, np.nan)
    speed = col.get("speed", nan) * length_unit_m
    if "vx" in col and "vy" in col and "speed" not in col:
        speed = np.hypot(col["vx"], col["vy"]) * length_unit_m
    angle = col.get("angle", nan)
    if "vx" in col and "vy" in col and "angle" not in col:
        angle = np.arctan2(col["vy"], col["vx"])
    xy = np.column_stack([col["x"], col["y"]]) * length_unit_m
    return Tracks(t, ids.astype(np.int64), xy, speed, angle, str(path))


def _rows(path: Path, limit: int | None = None) -> list[list[str]]:
    """The file's non-empty rows as fields (the first ``limit`` of them)."""
    with path.open(newline="") as f:
        if path.suffix.lower() == ".csv":
            rows = (r for r in csv.reader(f) if r and any(c.strip() for c in r))
        else:
            rows = (line.split() for line in f if line.strip() and not line.startswith("#"))
        return list(itertools.islice(rows, limit))


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _column_map(
    path: Path,
    columns: tuple[str, ...] | str | None,
    header: tuple[str, ...] | None,
    width: int | None,
) -> tuple[str, ...]:
    """The checked column map, cut to the file's ``width`` for the optional THÖR columns."""
    if isinstance(columns, str):
        if columns not in LAYOUTS:
            raise InputError(
                f"unknown layout {columns!r}",
                source=path,
                field="columns",
                hint=f"use one of {', '.join(LAYOUTS)} or name each column",
            )
        names = LAYOUTS[columns]
    elif columns is not None:
        names = tuple(columns)
    elif header is not None:
        names = header
    else:
        names = LAYOUTS["thor" if path.suffix.lower() == ".csv" else "eth_ucy"]
        if width is not None and 4 <= width < len(names):
            names = names[:width]  # THÖR's speed and angle columns are optional
    for name in names:
        if name not in COLUMN_NAMES and name not in DROPPED:
            raise InputError(
                f"unknown column {name!r}",
                source=path,
                field=name,
                hint=f"name columns from {', '.join(sorted(COLUMN_NAMES | DROPPED))} (- drops one)",
            )
    for need in ("id", "x", "y"):
        if need not in names:
            raise InputError("missing column", source=path, field=need)
    if ("frame" in names) == ("time" in names):
        raise InputError(
            "need exactly one of the columns frame and time", source=path, field="time"
        )
    if len(set(names) - DROPPED) != len([n for n in names if n not in DROPPED]):
        raise InputError(f"a column is named twice in {names}", source=path, field="columns")
    return names


def _numbers(path: Path, header: bool, width: int) -> NDArray[np.float64]:
    """``(N, width)`` floats of the data rows; InputError naming the first bad row."""
    delimiter = "," if path.suffix.lower() == ".csv" else None
    try:
        table = np.loadtxt(path, delimiter=delimiter, skiprows=int(header), ndmin=2)
    except ValueError:
        table = None  # a ragged row or a non-number: find it below
    if table is not None and (table.shape[1] == width or table.size == 0):
        return table.reshape(-1, width)
    rows = _rows(path)[int(header) :]
    widths = np.array([len(r) for r in rows], dtype=int)
    bad = np.flatnonzero(widths != width)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"data row {i + 1} has {widths[i]} columns, the column map {width}",
            source=path,
            field="columns",
            hint="give a column map with one name per column",
        )
    try:
        return np.array(rows, dtype=np.float64).reshape(-1, width)
    except ValueError as exc:
        raise InputError(f"not a number: {exc}", source=path, field="columns") from None
