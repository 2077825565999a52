"""Figures of agents: learning curves over training seeds, and driven paths on a cost map."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from testbed.figures.common import PLANNER_COLOURS, draw_cost, draw_grid, save_figure
from testbed.gym.agents.curves import SeedCurves
from worlds import OccupancyGrid, World

_PANELS = (
    ("return", "episode return"),
    ("success", "success rate"),
    ("cost", "episode cost"),
)


def plot_seed_curves(curves: Mapping[str, SeedCurves], window: int, out: str | Path) -> Path:
    """Mean +- std over runs of episode return, success and episode cost against steps.

    Args:
        curves: Per agent label, its pooled curves
            (:func:`testbed.gym.agents.curves.seed_curves`).
        window: Episodes per running mean (for the titles).
        out: PNG to write.
    """
    fig = Figure(figsize=(13, 3.8), layout="constrained")
    axes = fig.subplots(1, len(_PANELS), sharex=True)
    for label, c in curves.items():
        name = f"{label} ({c.runs} seed{'s' if c.runs > 1 else ''})"
        for ax, (key, _) in zip(axes, _PANELS, strict=True):
            (line,) = ax.plot(c.steps, c.mean[key], label=name)
            low, high = c.mean[key] - c.std[key], c.mean[key] + c.std[key]
            ax.fill_between(c.steps, low, high, color=line.get_color(), alpha=0.2, lw=0)
    for ax, (_, title) in zip(axes, _PANELS, strict=True):
        ax.set_title(f"{title} (mean of {window} episodes)")
        ax.set_xlabel("training steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("training curves: mean +- std over training seeds")
    return save_figure(fig, out)


def plot_paths(
    world: World,
    grid: OccupancyGrid,
    cost: NDArray[np.float64],
    paths: Mapping[str, Sequence[NDArray[np.float64]]],
    out: str | Path,
) -> Path:
    """One map panel per agent: the cost map and every path the agent drove (true poses).

    Args:
        world: The task's world (bounds, title).
        grid: The env's grid.
        cost: ``(H, W)`` the task's cost layer on ``grid``.
        paths: Per agent label, its episodes' ``(N, 2)`` true positions.
        out: PNG to write.
    """
    n = len(paths)
    cols = min(n, 3)
    rows = -(-n // cols)
    width_m, height_m = world.size_m
    fig = Figure(figsize=(5.2 * cols, 0.8 + 4.6 * rows * height_m / width_m), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax, (label, drives) in zip(axes, paths.items(), strict=False):
        draw_grid(ax, grid)
        draw_cost(ax, grid, cost, "alignability cost (1 = poor)")
        colour = PLANNER_COLOURS.get(label, "tab:green")
        for xy in drives:
            ax.plot(xy[:, 0], xy[:, 1], "-", color=colour, lw=0.9, alpha=0.7)
            ax.plot(*xy[0], "o", color="k", ms=2.5)
        ax.set_title(f"{label}: {len(drives)} episodes", fontsize=9)
        ax.set_xlim(world.bounds[0], world.bounds[2])
        ax.set_ylim(world.bounds[1], world.bounds[3])
    for ax in axes[n:]:
        ax.set_axis_off()
    fig.suptitle(f"{world.name}: driven paths on the cost map (MCL in the loop)")
    return save_figure(fig, out)
