"""What every figure shares: map layers, colours, legend placement and the PNG writer.

Matplotlib's object API only (``matplotlib.figure.Figure``, no pyplot state and no backend
switch): a figure is built, drawn and written without touching global settings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from worlds import OccupancyGrid, World

KIND_COLOURS = {
    "wall": "#404040",
    "shelf": "#b5651d",
    "pallet": "#2a7ab0",
    "clutter": "#6a9a3a",
    "map": "#202020",
}
DEFAULT_COLOUR = "#7f7f7f"
# Legends sit under the axes so that they never hide part of the map.
LEGEND_BELOW = {"loc": "upper center", "bbox_to_anchor": (0.5, -0.16), "ncol": 5, "fontsize": 8}


def draw_world(ax: Axes, world: World, show_routes: bool = True) -> None:
    """Obstacles coloured by kind, waypoints and the default route."""
    kinds = [b.kind for b in world.obstacles]
    polys = [b.corners() for b in world.obstacles]
    if polys:
        colours = [KIND_COLOURS.get(k, DEFAULT_COLOUR) for k in kinds]
        ax.add_collection(PolyCollection(polys, facecolors=colours, edgecolors="none"))
    for kind in sorted(set(kinds)):
        ax.plot([], [], "s", color=KIND_COLOURS.get(kind, DEFAULT_COLOUR), label=kind)
    if world.waypoints:
        xy = world.poses(list(world.waypoints))
        ax.plot(xy[:, 0], xy[:, 1], "k.", ms=4)
    if show_routes and world.routes:
        route = world.route_poses()
        ax.plot(
            route[:, 0],
            route[:, 1],
            "-",
            color="tab:red",
            lw=1.2,
            alpha=0.8,
            label=f"route '{world.default_route}'",
        )
    x0, y0, x1, y1 = world.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def draw_grid(ax: Axes, grid: OccupancyGrid) -> None:
    """The grid as a grey image: white free, black occupied, mid-grey unknown."""
    shade = np.select([grid.free, grid.occupied], [1.0, 0.0], 0.6)
    w, h = grid.size_m
    ox, oy = grid.origin[:2]
    ax.imshow(
        shade,
        origin="lower",
        cmap="gray",
        vmin=0,
        vmax=1,
        extent=(ox, ox + w, oy, oy + h),
        interpolation="nearest",
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")


# Shortest paths in red, risk-aware in blue, as in the source study's figures; risk-aware
# with the map of dynamics in green.
PLANNER_COLOURS = {"shortest": "tab:red", "risk_aware": "tab:blue", "risk_dynamics": "tab:green"}


def draw_cost(ax: Axes, grid: OccupancyGrid, cost: np.ndarray, label: str) -> None:
    """A per-cell cost (>= 0, usually in [0, 1]) over the grid's free cells, red where high."""
    w, h = grid.size_m
    ox, oy = grid.origin[:2]
    image = ax.imshow(
        np.ma.masked_where(~grid.free, cost),
        origin="lower",
        cmap="Reds",
        vmin=0.0,
        vmax=max(1.0, float(np.max(cost))),
        alpha=0.75,
        extent=(ox, ox + w, oy, oy + h),
        interpolation="nearest",
    )
    ax.figure.colorbar(image, ax=ax, label=label, shrink=0.8)


def save_figure(fig: Figure, out: str | Path) -> Path:
    """Write the figure as PNG (creating the folder); returns the path."""
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def map_axes(
    world: World, grid: OccupancyGrid, cost: np.ndarray | None = None, cost_label: str = ""
) -> tuple[Figure, Axes]:
    """A figure with one map panel: the grid, optionally a cost over it, the world's bounds.

    The figure is 10 inches wide and as tall as the world's aspect asks, for paths drawn
    on top.
    """
    width_m, height_m = world.size_m
    fig = Figure(figsize=(10, 1.5 + 8.0 * height_m / width_m), layout="constrained")
    ax = fig.add_subplot()
    draw_grid(ax, grid)
    if cost is not None:
        draw_cost(ax, grid, cost, cost_label)
    ax.set_xlim(world.bounds[0], world.bounds[2])
    ax.set_ylim(world.bounds[1], world.bounds[3])
    ax.set_ylabel("y (m)")
    return fig, ax
