"""Alignability figures: every layer of an alignability map over the robot's map."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from quality.alignability.cost_ramps import CostmapConfig
from quality.alignability.layers import AlignabilityMap
from testbed.figures.common import save_figure
from worlds.grid import OccupancyGrid


def plot_layers(
    amap: AlignabilityMap,
    grid: OccupancyGrid,
    out: str | Path,
    title: str = "",
    config: CostmapConfig | None = None,
) -> Path:
    """One panel per layer: the map in grey, low-alignability cells in red shades.

    The shade is the layer's cost (:meth:`AlignabilityMap.to_costmap`): white-ish where
    localisation is well constrained, deep red where it is not. Cells never evaluated
    (walls, a map's unknown space) are left uncoloured, so the map shows through: walls
    black, unknown space grey. Writes a PNG.
    """
    names = amap.names
    width_m, height_m = grid.size_m
    # Four panels a row for squarish maps, two for long thin ones.
    cols = 4 if height_m > 0.5 * width_m else 2
    rows = math.ceil(len(names) / cols)
    fig = Figure(figsize=(16, 1.2 + rows * (16 / cols) * height_m / width_m), layout="constrained")
    axes = fig.subplots(rows, cols, sharex=True, sharey=True, squeeze=False).ravel()
    ox, oy = grid.origin[:2]
    grid_extent = (ox, ox + width_m, oy, oy + height_m)
    h, w = amap.shape
    lx, ly = amap.origin[:2]
    layer_extent = (lx, lx + w * amap.resolution_m, ly, ly + h * amap.resolution_m)
    shade = np.where(grid.occupied, 0.0, np.where(grid.free, 1.0, 0.6))
    image = None
    for ax, name in zip(axes, names, strict=False):
        ax.imshow(shade, origin="lower", cmap="gray", vmin=0, vmax=1, extent=grid_extent)
        cost = np.ma.masked_where(~amap.evaluated, amap.to_costmap(name, config))
        image = ax.imshow(
            cost,
            origin="lower",
            cmap="Reds",
            vmin=0.0,
            vmax=1.0,
            alpha=0.85,
            extent=layer_extent,
            interpolation="nearest",
        )
        v = amap.layer(name)[amap.evaluated]
        ax.set_title(f"{name}: {v.min():.3g} .. {v.max():.3g}", fontsize=10)
        ax.set_aspect("equal")
    for ax in axes[len(names) :]:
        ax.set_visible(False)
    if image is not None:
        fig.colorbar(image, ax=axes.tolist(), shrink=0.6, label="cost (1 = poorly alignable)")
    if title:
        fig.suptitle(title)
    return save_figure(fig, out)
