"""How well a replay's scans fit the map at its estimates: judged without a reference.

Per scan, at the estimate (through the lidar's mount):

- **agreement**: the share of valid end points within :data:`NEAR_CELLS` cells, and at
  least :data:`NEAR_MIN_M`, of an occupied cell (the map's distance field; an end point
  outside the map is not near);
- **log-likelihood**: MCL's likelihood-field sensor model (``mcl`` section), its mean over
  the scan's valid end points.

A run **loses the map** when the agreement stays below :data:`LOST_AGREEMENT` for at least
:data:`LOST_AFTER_S` seconds of scans while the robot drives at least :data:`LOST_AFTER_M`
(odometry): the estimate has left the place the scans were taken, or the map is not of
this place. A robot standing before a scene the map does not hold (a door, a crowd) is not
lost: on the ACES log it stood 20 s at 0.2 agreement, then drove on at 0.8.
:func:`write_agreement` writes ``agreement.csv`` (with the introspection monitor's risk and
the alignability at the estimate), ``summary.json`` (APE null without a reference) and
``run.png`` (the map, the trajectory coloured by agreement, and a few scans' end points).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from testbed.experiments.metrics import travelled
from testbed.experiments.runner import MonitorLog
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.introspection import COMPONENTS
from testbed.localisation.sensor_model import likelihood_field_table, scan_log_likelihoods
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec, Scan
from worlds.se2 import transform_points

# An end point this many cells or fewer from an occupied cell agrees with the map ...
NEAR_CELLS = 1
# ... or this close (m), whatever the resolution: one 2.5 cm cell is finer than a real
# lidar's noise (the ACES runs at 0.78-0.84 agreement on a 5 cm map read 0.60-0.70 on a
# 2.5 cm one with one cell).
NEAR_MIN_M = 0.05
# Below this share of agreeing end points a scan does not fit the map (the lost
# run fell from 0.87 to 0.04; the tracked ACES runs average 0.75-0.84, the one that
# started half a turn off 0.30).
LOST_AGREEMENT = 0.3
# ... this long in a row (s) and this far driven (m) is a lost map, not a doorway or a crowd.
LOST_AFTER_S = 5.0
LOST_AFTER_M = 2.0
# Scans whose end points run.png draws at their estimates, spread evenly over the run.
SHOWN_SCANS = 4


@dataclass(frozen=True)
class Agreement:
    """Scan-to-map agreement along a replay.

    Args:
        t_s: ``(T,)`` scan stamps (s).
        share: ``(T,)`` share of end points near an occupied cell (NaN: no valid beam).
        log_likelihood: ``(T,)`` mean per-beam log-likelihood of the sensor model.
        lost_at_s: Stamp where the map was lost (the first scan of the long low stretch),
            or ``None``.
    """

    t_s: NDArray[np.float64]
    share: NDArray[np.float64]
    log_likelihood: NDArray[np.float64]
    lost_at_s: float | None

    @property
    def outcome(self) -> str:
        return "tracked" if self.lost_at_s is None else "lost_map"


def scan_agreement(
    scans: list[Scan],
    poses: NDArray[np.float64],
    odom: NDArray[np.float64],
    grid: OccupancyGrid,
    config: ExperimentConfig,
) -> Agreement:
    """Agreement of every scan at its ``(T, 3)`` estimate, with the ``(T, 3)`` odometry at
    the scans (see the module docstring)."""
    table, _ = likelihood_field_table(grid, config.mcl, config.lidar.max_range_m)
    near = grid.distance_field <= max(NEAR_CELLS * grid.resolution_m, NEAR_MIN_M) + 1e-9
    h, w = grid.shape
    share = np.full(len(scans), np.nan)
    loglik = np.full(len(scans), np.nan)
    poses_grid = np.ascontiguousarray(grid.poses_to_grid_frame(poses))
    for i, scan in enumerate(scans):
        points = np.ascontiguousarray(config.lidar.to_base(scan.points()))
        if not len(points):
            continue
        world = transform_points(poses[i], points)
        cells = np.floor(grid.to_grid_frame(world) / grid.resolution_m)
        col, row = cells[:, 0].astype(np.int64), cells[:, 1].astype(np.int64)
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        hit = np.zeros(len(points), dtype=bool)
        hit[inside] = near[row[inside], col[inside]]
        share[i] = hit.mean()
        ll = scan_log_likelihoods(table, grid.resolution_m, poses_grid[i : i + 1], points)
        loglik[i] = ll[0] / len(points)
    t_s = np.array([s.stamp_s for s in scans])
    return Agreement(t_s, share, loglik, _lost_at(t_s, travelled(odom), share))


def _lost_at(
    t_s: NDArray[np.float64], travelled_m: NDArray[np.float64], share: NDArray[np.float64]
) -> float | None:
    """The first stamp of a stretch at least :data:`LOST_AFTER_S` long and
    :data:`LOST_AFTER_M` driven (``travelled_m``: odometry path length at each scan) where
    every scan's agreement is below :data:`LOST_AGREEMENT`, or ``None``."""
    low = (np.nan_to_num(share, nan=1.0) < LOST_AGREEMENT).astype(np.int8)
    steps = np.diff(np.concatenate([[0], low, [0]]))
    starts, ends = np.flatnonzero(steps == 1), np.flatnonzero(steps == -1) - 1
    long_enough = np.flatnonzero(
        (t_s[ends] - t_s[starts] >= LOST_AFTER_S)
        & (travelled_m[ends] - travelled_m[starts] >= LOST_AFTER_M)
    )
    return float(t_s[starts[long_enough[0]]]) if len(long_enough) else None


def write_agreement(
    out: Path,
    agreement: Agreement,
    grid: OccupancyGrid,
    poses: NDArray[np.float64],
    ape_rmse_m: float | None,
    monitor: MonitorLog,
    scans: list[Scan],
    lidar: LidarSpec,
) -> None:
    """``agreement.csv`` (per scan: agreement, log-likelihood, the introspection monitor's
    risk and flag and Nobili's alpha at the estimate, NaN where it did not check),
    ``summary.json`` and ``run.png`` (with the end points of :data:`SHOWN_SCANS` scans)
    into ``out``."""
    from testbed.figures.replay import replay_figure

    risk = np.asarray(monitor.risk, dtype=float)
    alpha = np.exp(
        -np.array(monitor.components).reshape(len(risk), -1)[:, COMPONENTS.index("alignability")]
    )
    checked = np.isfinite(risk)
    with (out / "agreement.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            ["t_s", "agreement", "log_likelihood", "monitor_risk", "monitor_flag", "alpha_nobili"]
        )
        writer.writerows(
            zip(
                agreement.t_s,
                agreement.share,
                agreement.log_likelihood,
                risk,
                np.asarray(monitor.flag, dtype=int),
                alpha,
                strict=True,
            )
        )
    share = agreement.share[np.isfinite(agreement.share)]
    summary = {
        "ape_rmse_m": ape_rmse_m,
        "outcome": agreement.outcome,
        "lost_at_s": agreement.lost_at_s,
        "agreement_mean": float(share.mean()) if len(share) else None,
        "agreement_min": float(share.min()) if len(share) else None,
        "agreement_below_lost_level": float((share < LOST_AGREEMENT).mean())
        if len(share)
        else None,
        "log_likelihood_mean": float(np.nanmean(agreement.log_likelihood)),
        "monitor_checks": int(checked.sum()),
        "monitor_flagged_share": float(np.asarray(monitor.flag)[checked].mean())
        if checked.any()
        else None,
        "monitor_risk_mean": float(risk[checked].mean()) if checked.any() else None,
        "alpha_nobili_mean": float(alpha[checked].mean()) if checked.any() else None,
        "near_m": max(NEAR_CELLS * grid.resolution_m, NEAR_MIN_M),
        "lost_agreement": LOST_AGREEMENT,
        "lost_after_s": LOST_AFTER_S,
        "lost_after_m": LOST_AFTER_M,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    shown = np.unique(np.linspace(0, len(scans) - 1, min(SHOWN_SCANS, len(scans))).astype(int))
    end_points = [transform_points(poses[i], lidar.to_base(scans[i].points())) for i in shown]
    replay_figure(grid, poses, agreement.share, end_points, out / "run.png")
