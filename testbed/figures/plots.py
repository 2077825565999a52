"""Figures. Matplotlib's object API only (no pyplot state); every function writes a PNG."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from worlds import OccupancyGrid, Scan, World

if TYPE_CHECKING:
    from testbed.experiments.compare import Comparison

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


def plot_world_overview(
    world: World, grid: OccupancyGrid, scan: Scan, expected_ranges_m: np.ndarray, out: Path
) -> Path:
    """World, its grid, and a scan from PyBullet beside the grid ray caster's prediction."""
    width_m, height_m = world.size_m
    fig = Figure(figsize=(14, 2.0 + 6.4 * height_m / width_m), layout="constrained")
    ax_world, ax_grid = fig.subplots(1, 2, sharex=True, sharey=True)
    draw_world(ax_world, world)
    ax_world.set_title(
        f"{world.name}: {len(world.obstacles)} obstacles, "
        f"{len(world.waypoints)} waypoints, {len(world.routes)} routes"
    )
    ax_world.legend(**LEGEND_BELOW)

    draw_grid(ax_grid, grid)
    pose = scan.pose_world
    expected = Scan(expected_ranges_m, scan.angles_rad, pose)
    pts = scan.points_world()
    exp = expected.points_world()
    ax_grid.plot(exp[:, 0], exp[:, 1], ".", color="tab:orange", ms=3, label="grid ray cast")
    ax_grid.plot(pts[:, 0], pts[:, 1], ".", color="tab:blue", ms=2, label="PyBullet lidar")
    ax_grid.plot(*pose[:2], "o", color="tab:red", ms=6, label="robot")
    ax_grid.arrow(
        pose[0],
        pose[1],
        np.cos(pose[2]),
        np.sin(pose[2]),
        color="tab:red",
        width=0.08,
        length_includes_head=True,
    )
    ax_grid.set_title(
        f"grid {grid.shape[1]}x{grid.shape[0]} at {grid.resolution_m:g} m, "
        f"scan of {scan.valid.sum()}/{scan.ranges_m.size} returns"
    )
    ax_grid.legend(**LEGEND_BELOW)
    return save_figure(fig, out)


# Covariance ellipses are drawn at this many standard deviations (2 sigma: ~86 % in 2D).
ELLIPSE_SIGMAS = 2.0
# ... and about every this many seconds of the run.
ELLIPSE_EVERY_S = 2.0


def _cov_ellipse(ax: Axes, xy: np.ndarray, cov_xy: np.ndarray, **kwargs: object) -> None:
    """A ``ELLIPSE_SIGMAS``-sigma ellipse of a ``(2, 2)`` position covariance at ``xy``."""
    from matplotlib.patches import Ellipse

    vals, vecs = np.linalg.eigh(0.5 * (cov_xy + cov_xy.T))
    vals = np.clip(vals, 0.0, None)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    w, h = 2.0 * ELLIPSE_SIGMAS * np.sqrt(vals[::-1])
    ax.add_patch(Ellipse(tuple(xy), w, h, angle=angle, fill=False, **kwargs))


def plot_run(
    world: World,
    grid: OccupancyGrid,
    t_s: np.ndarray,
    pose_true: np.ndarray,
    pose_est: np.ndarray,
    cov: np.ndarray,
    error_m: np.ndarray,
    out: Path,
    title: str = "",
) -> Path:
    """A driven run: map with ground truth, estimate and covariance ellipses; error over time.

    Args:
        world: The world (its default route is not drawn; the driven path is).
        grid: The robot's map, drawn underneath.
        t_s: ``(T,)`` times (s).
        pose_true: ``(T, 3)`` true poses, world frame.
        pose_est: ``(T, 3)`` estimated poses, world frame.
        cov: ``(T, 3, 3)`` estimate covariances (m^2, rad^2).
        error_m: ``(T,)`` position error (m).
        out: PNG to write.
        title: Title of the map panel.
    """
    width_m, height_m = world.size_m
    fig = Figure(figsize=(12, 3.0 + 8.0 * height_m / width_m), layout="constrained")
    ax_map, ax_err = fig.subplots(2, 1, height_ratios=(3, 1))
    draw_grid(ax_map, grid)
    ax_map.plot(pose_true[:, 0], pose_true[:, 1], "-", color="tab:green", lw=1.5, label="truth")
    ax_map.plot(pose_est[:, 0], pose_est[:, 1], "--", color="tab:blue", lw=1.0, label="MCL")
    if len(t_s) > 1:
        dt = float(np.median(np.diff(t_s)))
        every = max(1, round(ELLIPSE_EVERY_S / dt)) if dt > 0 else 1
        for k in range(0, len(t_s), every):
            _cov_ellipse(ax_map, pose_est[k, :2], cov[k, :2, :2], color="tab:red", lw=0.8)
    ax_map.plot([], [], "o", mfc="none", color="tab:red", label=f"{ELLIPSE_SIGMAS:g}-sigma cov")
    ax_map.plot(*pose_true[0, :2], "k^", ms=7, label="start")
    ax_map.set_title(title)
    ax_map.legend(**LEGEND_BELOW)
    ax_err.plot(t_s, error_m, color="tab:blue", label="position error")
    sigma = np.sqrt(np.clip(cov[:, 0, 0] + cov[:, 1, 1], 0.0, None))
    ax_err.plot(t_s, sigma, color="tab:red", lw=0.8, label="sqrt(tr cov_xy)")
    ax_err.set_xlabel("t (s)")
    ax_err.set_ylabel("error (m)")
    ax_err.set_ylim(bottom=0.0)
    ax_err.grid(True, alpha=0.3)
    ax_err.legend(fontsize=8, loc="upper right")
    return save_figure(fig, out)


# Shortest paths in red, risk-aware in blue, as in the source study's figures.
PLANNER_COLOURS = {"shortest": "tab:red", "risk_aware": "tab:blue"}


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


def save_figure(fig: Figure, out: str | Path) -> Path:
    """Write the figure as PNG (creating the folder); returns the path."""
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
