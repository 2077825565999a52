"""The figures of a sweep: over the risk weight, localisation error against path length; of a
search, the objective of each trial and the best so far."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from matplotlib.figure import Figure

from testbed.figures.common import PLANNER_COLOURS, save_figure

if TYPE_CHECKING:
    import pandas as pd

    from testbed.sweeps.records import FrontPoint


def plot_pareto(
    points: Sequence[FrontPoint], knees: Sequence[FrontPoint], title: str, out: str | Path
) -> Path:
    """One panel per (world, lidar range): mean APE rmse (m) against the path-length
    overhead (%) over the risk weight lambda, the front joined, its knee ringed."""
    panels = sorted({(p.world, p.lidar_range_m) for p in points})
    cols = min(len(panels), 2) or 1
    rows = max(1, -(-len(panels) // cols))
    fig = Figure(figsize=(5.0 * cols, 4.0 * rows), layout="constrained")
    fig.suptitle(title)
    for k, (world, lidar) in enumerate(panels):
        ax = fig.add_subplot(rows, cols, k + 1)
        mine = sorted(
            (p for p in points if (p.world, p.lidar_range_m) == (world, lidar)),
            key=lambda p: p.length_overhead,
        )
        front = [p for p in mine if p.on_front]
        colour = PLANNER_COLOURS["risk_aware"]
        ax.plot(
            [100 * p.length_overhead for p in front],
            [p.ape_rmse_m for p in front],
            "-",
            color=colour,
            lw=1.2,
            label="front",
        )
        for p in mine:
            ax.plot(
                100 * p.length_overhead,
                p.ape_rmse_m,
                "o" if p.on_front else "x",
                color=colour if p.on_front else "grey",
            )
            ax.annotate(
                f"λ={p.weight:g}",
                (100 * p.length_overhead, p.ape_rmse_m),
                xytext=(4, 4),
                textcoords="offset points",
                fontsize=8,
            )
        for p in knees:
            if (p.world, p.lidar_range_m) == (world, lidar):
                ax.plot(
                    100 * p.length_overhead,
                    p.ape_rmse_m,
                    "o",
                    ms=14,
                    mfc="none",
                    mec="k",
                    label=f"knee (λ={p.weight:g})",
                )
        ax.set_title(f"{Path(world).stem}, lidar {lidar:g} m")
        ax.set_xlabel("path length over the shortest (%)")
        ax.set_ylabel("mean APE rmse (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save_figure(fig, out)


def plot_search(trials: pd.DataFrame, title: str, out: str | Path) -> Path:
    """A search's history: each trial's objective (dots) and the best so far (steps), by
    trial number; trials without a value are left out."""
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    scored = trials[trials.value.notna()]
    colour = PLANNER_COLOURS["risk_aware"]
    ax.plot(scored.number, scored.value, "o", color=colour, label="trial")
    ax.step(scored.number, scored.best_so_far, where="post", color="k", lw=1.2, label="best so far")
    ax.set_title(title)
    ax.set_xlabel("trial")
    ax.set_ylabel("objective")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, out)
