"""Planning figures: a query's plans over the map and its risk layer."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from planners import PlanResult
from testbed.figures.common import map_axes, save_figure
from worlds import OccupancyGrid, World

# Shortest red and risk-aware blue, as in the source study; the grid optimum dashed black.
PATH_COLOURS = {"shortest": "tab:red", "risk-aware": "tab:blue", "grid optimum": "black"}


def plot_plans(
    world: World,
    grid: OccupancyGrid,
    risk: NDArray[np.float64] | None,
    results: Mapping[str, PlanResult],
    out: str | Path,
) -> Path:
    """The risk layer over the map with each plan drawn on it; writes ``out`` (PNG)."""
    fig, ax = map_axes(world, grid, risk, "risk")
    for name, r in results.items():
        if len(r.waypoints_xy):
            xy = r.waypoints_xy
            style = "--" if name == "grid optimum" else "-"
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                style,
                color=PATH_COLOURS.get(name, "tab:green"),
                lw=1.6,
                label=f"{name} ({r.length_m:.1f} m)",
            )
    first = next(iter(results.values())).waypoints_xy
    if len(first):
        ax.plot(*first[0], "go", ms=7, label="start")
        ax.plot(*first[-1], "k*", ms=10, label="goal")
    fig.legend(loc="outside lower center", ncol=5, fontsize=8)
    return save_figure(fig, out)
