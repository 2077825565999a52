"""The figure of a replay without a reference: the map, and the estimated trajectory coloured
by how well each scan fits the map there (:mod:`testbed.io.agreement`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from testbed.figures.common import draw_grid, save_figure
from worlds import OccupancyGrid


def replay_figure(
    grid: OccupancyGrid,
    poses: NDArray[np.float64],
    agreement: NDArray[np.float64],
    end_points: list[NDArray[np.float64]],
    out: Path,
) -> Path:
    """``run.png``: the grid, the ``(T, 3)`` estimates coloured by the ``(T,)`` agreement
    (share of scan end points near an occupied cell; 0 red to 1 green), start and end
    marked, and ``end_points`` (each ``(M, 2)``, map frame: a few scans placed at their
    estimates) over the map, where a misplaced scan shows as points off the walls."""
    w, h = grid.size_m
    fig = Figure(figsize=(9, 1.5 + 8.0 * h / w), layout="constrained")
    ax = fig.subplots()
    draw_grid(ax, grid)
    dots = ax.scatter(
        poses[:, 0], poses[:, 1], c=agreement, cmap="RdYlGn", vmin=0.0, vmax=1.0, s=4, zorder=3
    )
    for k, points in enumerate(end_points):
        label = "scan end points at the estimate" if k == 0 else None
        ax.plot(points[:, 0], points[:, 1], ".", color="tab:blue", ms=2, label=label, zorder=3)
    ax.plot(*poses[0, :2], "k^", ms=8, label="start", zorder=4)
    ax.plot(*poses[-1, :2], "ks", ms=7, label="end", zorder=4)
    pad = 2.0
    ax.set_xlim(poses[:, 0].min() - pad, poses[:, 0].max() + pad)
    ax.set_ylim(poses[:, 1].min() - pad, poses[:, 1].max() + pad)
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right")
    fig.colorbar(dots, ax=ax, label="scan-to-map agreement")
    ax.set_title(f"replay: {len(poses)} scans, mean agreement {np.nanmean(agreement):.2f}")
    return save_figure(fig, out)
