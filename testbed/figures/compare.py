"""Figures of the comparison of shortest, risk-aware (and risk-dynamics) paths."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from testbed.figures.common import PLANNER_COLOURS, map_axes, save_figure
from worlds import OccupancyGrid, World

# One pair's planned paths: start pose, goal pose and ``{kind: (K, 2) path}``.
PairPaths = tuple[NDArray[np.float64], NDArray[np.float64], Mapping[str, NDArray[np.float64]]]


def plot_comparison_paths(
    world: World,
    grid: OccupancyGrid,
    cost: NDArray[np.float64],
    layer: str,
    pairs: Sequence[PairPaths],
    lidar_range_m: float,
    out: str | Path,
) -> Path:
    """The cost map (from alignability ``layer``) with every pair's paths by kind."""
    fig, ax = map_axes(world, grid, cost, f"cost from {layer} (1 = poor)")
    for i, (start, goal, paths) in enumerate(pairs):
        for kind, xy in paths.items():
            label = f"{kind.replace('_', '-')} paths" if i == 0 else None
            ax.plot(xy[:, 0], xy[:, 1], "-", color=PLANNER_COLOURS[kind], lw=1.4, label=label)
        ax.plot(*start[:2], "go", ms=5, label="starts" if i == 0 else None)
        ax.plot(*goal[:2], "k*", ms=8, label="goals" if i == 0 else None)
        ax.annotate(str(i), start[:2], xytext=(3, 3), textcoords="offset points", fontsize=7)
    kinds = dict.fromkeys(k.replace("_", "-") for _, _, paths in pairs for k in paths)
    ax.set_title(f"{world.name}: {' vs '.join(kinds)} (lidar {lidar_range_m:g} m)")
    fig.legend(loc="outside lower center", ncol=5, fontsize=8)
    return save_figure(fig, out)


def plot_comparison_errors(
    errors: Mapping[str, Mapping[str, NDArray[np.float64]]], seeds: int, out: str | Path
) -> Path:
    """Box plot of the per-step localisation error per pair and planner, over all seeds.

    Args:
        errors: ``{pair: {kind: (N,) errors of every step of every seed (m)}}``, the kinds
            in the same order for every pair.
        seeds: Runs per pair and planner (for the title).
        out: PNG to write.
    """
    names = list(errors)
    kinds = list(errors[names[0]]) if names else []
    step = len(kinds) + 1.0  # a box per kind, then a gap
    fig = Figure(figsize=(max(6.0, 0.4 * step * len(names) + 2.0), 4.5), layout="constrained")
    ax = fig.add_subplot()
    for k, kind in enumerate(kinds):
        data = [errors[n][kind] for n in names]
        positions = np.arange(len(names)) * step + k
        parts = ax.boxplot(
            data, positions=positions, widths=0.8, patch_artist=True, showfliers=False
        )
        for box in parts["boxes"]:
            box.set_facecolor(PLANNER_COLOURS[kind])
            box.set_alpha(0.6)
        ax.plot([], [], "s", color=PLANNER_COLOURS[kind], label=kind.replace("_", "-"))
    ax.set_xticks(
        np.arange(len(names)) * step + (len(kinds) - 1) / 2,
        names,
        rotation=30,
        ha="right",
        fontsize=7,
    )
    ax.set_ylabel("localisation error (m)")
    ax.set_title(f"localisation error per pair ({seeds} seeds, whiskers 1.5 IQR)")
    ax.legend()
    return save_figure(fig, out)
