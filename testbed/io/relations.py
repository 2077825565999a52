"""The Freiburg SLAM benchmark's relations metric (Kümmerle et al., Autonomous Robots 27(4), 2009).

A ``.relations`` file holds one relation per line, ``t1 t2 x y z roll pitch yaw``: the
robot's pose at ``t2`` in its frame at ``t1`` (m, rad; ``#`` lines are comments), with the
stamps in the log's time base. The error of a trajectory on relation ``i`` is
``E_i = (T(t1)^-1 T(t2)) expected_i^-1`` (as Cartographer's
``compute_relations_metrics_main.cc`` evaluates it), poses interpolated linearly at both
stamps (yaw along the shorter arc); its translational error is ``|t(E_i)|`` (m) and its
rotational error ``|angle(E_i)|`` (deg). The benchmark reports, translation and rotation
apart, mean ± sample std over the relations of the absolute errors and of their squares
(Freiburg's ``metricEvaluator``, weights ``1,1,1,0,0,0`` / ``0,0,0,1,1,1``; ``-q`` squares).
Planar: z, roll and pitch are read and ignored.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from worlds.errors import InputError
from worlds.se2 import compose, inverse, relative, wrap_angle

# Columns of a relation line.
_COLUMNS = 8


@dataclass(frozen=True)
class Relations:
    """Relations of one log.

    Args:
        t1_s: ``(R,)`` first stamps (s).
        t2_s: ``(R,)`` second stamps (s).
        expected: ``(R, 3)`` pose at ``t2`` in the frame at ``t1`` (m, rad).
    """

    t1_s: NDArray[np.float64]
    t2_s: NDArray[np.float64]
    expected: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.t1_s)


@dataclass(frozen=True)
class RelationsMetric:
    """The benchmark's numbers (mean ± sample std over the relations).

    Args:
        count: Relations scored.
        trans_m: Mean and std of the absolute translational error (m).
        trans_sq_m2: Of its square (m^2).
        rot_deg: Mean and std of the absolute rotational error (deg).
        rot_sq_deg2: Of its square (deg^2).
        trans_max_m: The largest translational error (m).
    """

    count: int
    trans_m: tuple[float, float]
    trans_sq_m2: tuple[float, float]
    rot_deg: tuple[float, float]
    rot_sq_deg2: tuple[float, float]
    trans_max_m: float

    def as_dict(self) -> dict:
        return asdict(self)


def read_relations(path: str | Path) -> Relations:
    """A ``.relations`` file.

    Raises:
        InputError: A missing file, a line without eight numbers, or no relations.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", source=path, field="--relations")
    rows = []
    for line_no, line in enumerate(path.read_text().splitlines(), start=1):
        tokens = line.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        try:
            values = [float(v) for v in tokens[:_COLUMNS]]
        except ValueError:
            values = []
        if len(values) != _COLUMNS or not all(math.isfinite(v) for v in values):
            raise InputError(
                "a relation needs eight numbers 't1 t2 x y z roll pitch yaw'",
                source=path,
                field=f"line {line_no}",
            )
        rows.append(values)
    if not rows:
        raise InputError("no relations", source=path, field="--relations")
    a = np.array(rows)
    return Relations(a[:, 0], a[:, 1], a[:, [2, 3, 7]])


def interpolate_poses(
    t_s: NDArray[np.float64], poses: NDArray[np.float64], at_s: ArrayLike
) -> NDArray[np.float64]:
    """``(M, 3)`` poses at ``at_s``, linear between the two nearest of ``poses`` (``(T, 3)``
    at ascending ``t_s``), the yaw along the shorter arc; ``at_s`` within ``t_s``."""
    at = np.asarray(at_s, dtype=float)
    i = np.clip(np.searchsorted(t_s, at, side="right") - 1, 0, len(t_s) - 2)
    span = t_s[i + 1] - t_s[i]
    w = np.where(span > 0, (at - t_s[i]) / np.where(span > 0, span, 1.0), 0.0)
    a, b = poses[i], poses[i + 1]
    xy = a[:, :2] + w[:, None] * (b[:, :2] - a[:, :2])
    yaw = wrap_angle(a[:, 2] + w * wrap_angle(b[:, 2] - a[:, 2]))
    return np.column_stack([xy, yaw])


def check_span(relations: Relations, t0_s: float, t1_s: float, source: str | Path) -> None:
    """Fail unless every relation stamp lies in ``[t0_s, t1_s]``.

    Raises:
        InputError: Naming how many stamps fall outside and the first of them.
    """
    stamps = np.concatenate([relations.t1_s, relations.t2_s])
    outside = (stamps < t0_s) | (stamps > t1_s)
    if outside.any():
        bad = float(stamps[outside][0])
        raise InputError(
            f"{int(outside.sum())} relation stamps (first {bad:.6f} s) fall outside the log's "
            f"{t0_s:.6f} to {t1_s:.6f} s",
            source=source,
            hint="give the relations of this log (their stamps are in its time base)",
        )


def relation_errors(
    relations: Relations,
    t_s: NDArray[np.float64],
    poses: NDArray[np.float64],
    source: str | Path = "relations",
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(R,)`` translational (m) and rotational (rad, absolute) error of each relation.

    Args:
        relations: The relations.
        t_s: ``(T,)`` ascending stamps of the trajectory (the log's time base).
        poses: ``(T, 3)`` its poses.
        source: The relations file, named in errors.

    Raises:
        InputError: A relation's stamp lies outside the trajectory's time span.
    """
    check_span(relations, float(t_s[0]), float(t_s[-1]), source)
    p1 = interpolate_poses(t_s, poses, relations.t1_s)
    p2 = interpolate_poses(t_s, poses, relations.t2_s)
    err = compose(relative(p1, p2), inverse(relations.expected))
    return np.hypot(err[:, 0], err[:, 1]), np.abs(wrap_angle(err[:, 2]))


def _mean_std(values: NDArray[np.float64]) -> tuple[float, float]:
    std = float(np.std(values, ddof=1)) if len(values) > 1 else 0.0
    return float(np.mean(values)), std


def relations_metric(
    relations: Relations,
    t_s: NDArray[np.float64],
    poses: NDArray[np.float64],
    source: str | Path = "relations",
) -> RelationsMetric:
    """The benchmark's metric of a trajectory (see the module docstring)."""
    trans, rot = relation_errors(relations, t_s, poses, source)
    rot_deg = np.degrees(rot)
    return RelationsMetric(
        count=len(trans),
        trans_m=_mean_std(trans),
        trans_sq_m2=_mean_std(trans**2),
        rot_deg=_mean_std(rot_deg),
        rot_sq_deg2=_mean_std(rot_deg**2),
        trans_max_m=float(trans.max()),
    )
