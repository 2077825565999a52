"""Planning figures: a query's plans over the map and its risk layer."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from planners import PlanResult
from testbed.figures.common import LEGEND_BELOW, draw_cost, draw_grid, save_figure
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
    width_m, height_m = world.size_m
    fig = Figure(figsize=(10, 1.5 + 8.0 * height_m / width_m), layout="constrained")
    ax = fig.add_subplot()
    draw_grid(ax, grid)
    if risk is not None:
        draw_cost(ax, grid, risk, "risk")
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
    ax.set_xlim(world.bounds[0], world.bounds[2])
    ax.set_ylim(world.bounds[1], world.bounds[3])
    ax.set_ylabel("y (m)")
    ax.legend(**LEGEND_BELOW)
    return save_figure(fig, out)
