"""Figures of the comparison of shortest and risk-aware paths."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from testbed.figures.common import LEGEND_BELOW, PLANNER_COLOURS, draw_cost, draw_grid, save_figure

if TYPE_CHECKING:
    from testbed.experiments.compare import Comparison


def plot_comparison_paths(comparison: Comparison, out: str | Path) -> Path:
    """The alignability cost map with every pair's shortest and risk-aware paths."""
    world, grid = comparison.world, comparison.grid
    width_m, height_m = world.size_m
    fig = Figure(figsize=(10, 1.5 + 8.0 * height_m / width_m), layout="constrained")
    ax = fig.add_subplot()
    draw_grid(ax, grid)
    draw_cost(ax, grid, comparison.cost, f"cost from {comparison.config.layer} (1 = poor)")
    for i, p in enumerate(comparison.pairs):
        for kind, result in p.plans.items():
            xy = result.waypoints_xy
            label = f"{kind.replace('_', '-')} paths" if i == 0 else None
            ax.plot(xy[:, 0], xy[:, 1], "-", color=PLANNER_COLOURS[kind], lw=1.4, label=label)
        ax.plot(*p.start[:2], "go", ms=5, label="starts" if i == 0 else None)
        ax.plot(*p.goal[:2], "k*", ms=8, label="goals" if i == 0 else None)
        ax.annotate(str(i), p.start[:2], xytext=(3, 3), textcoords="offset points", fontsize=7)
    ax.set_xlim(world.bounds[0], world.bounds[2])
    ax.set_ylim(world.bounds[1], world.bounds[3])
    ax.set_ylabel("y (m)")
    ax.set_title(
        f"{world.name}: shortest vs risk-aware (lidar {comparison.config.lidar_range_m:g} m)"
    )
    ax.legend(**LEGEND_BELOW)
    return save_figure(fig, out)


def plot_comparison_errors(comparison: Comparison, out: str | Path) -> Path:
    """Box plot of the per-step localisation error, per pair and planner, over all seeds."""
    names = [p.name for p in comparison.pairs]
    fig = Figure(figsize=(max(6.0, 1.2 * len(names) + 2.0), 4.5), layout="constrained")
    ax = fig.add_subplot()
    for k, kind in enumerate(("shortest", "risk_aware")):
        data = [
            np.concatenate(
                [d.result.error_m for d in comparison.drives if d.pair == n and d.planner == kind]
            )
            for n in names
        ]
        positions = np.arange(len(names)) * 3.0 + k
        parts = ax.boxplot(
            data, positions=positions, widths=0.8, patch_artist=True, showfliers=False
        )
        for box in parts["boxes"]:
            box.set_facecolor(PLANNER_COLOURS[kind])
            box.set_alpha(0.6)
        ax.plot([], [], "s", color=PLANNER_COLOURS[kind], label=kind.replace("_", "-"))
    ax.set_xticks(np.arange(len(names)) * 3.0 + 0.5, names, rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("localisation error (m)")
    ax.set_title(f"localisation error per pair ({comparison.config.seeds} seeds, whiskers 1.5 IQR)")
    ax.legend()
    return save_figure(fig, out)
