"""Figures of one world and one driven run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection
from matplotlib.figure import Figure

from testbed.figures.common import LEGEND_BELOW, draw_grid, draw_world, save_figure
from testbed.sim.records import ActorTracks
from worlds import OccupancyGrid, Scan, World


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
    actors: ActorTracks | None = None,
) -> Path:
    """A driven run: map with ground truth, estimate and covariance ellipses (and the actors'
    tracks); error over time.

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
        actors: The people's and forklifts' tracks, drawn under the robot's with their
            last positions.
    """
    width_m, height_m = world.size_m
    fig = Figure(figsize=(12, 3.0 + 8.0 * height_m / width_m), layout="constrained")
    ax_map, ax_err = fig.subplots(2, 1, height_ratios=(3, 1))
    draw_grid(ax_map, grid)
    if actors is not None:
        _draw_actors(ax_map, actors)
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


def _draw_actors(ax: Axes, actors: ActorTracks) -> None:
    """People's tracks (thin lines, last positions as discs) and forklifts' (centre lines,
    last footprints)."""
    people, boxes = actors.people_xy, actors.forklifts
    if people.shape[1]:
        ax.add_collection(
            LineCollection(people.transpose(1, 0, 2), colors="tab:orange", lw=0.5, alpha=0.5)
        )
        last = people[-1]
        shown = np.isfinite(last[:, 0])
        diameters = 2.0 * actors.people_radius_m[shown]
        ax.add_collection(
            EllipseCollection(
                diameters,
                diameters,
                np.zeros(int(shown.sum())),
                units="xy",
                offsets=last[shown],
                offset_transform=ax.transData,
                color="tab:orange",
                alpha=0.7,
            )
        )
        seen = int(np.isfinite(people[..., 0]).any(axis=0).sum())  # replayed people come and go
        ax.plot([], [], "o", color="tab:orange", label=f"{seen} people")
    if boxes.shape[1]:
        ax.add_collection(
            LineCollection(boxes[:, :, :2].transpose(1, 0, 2), colors="tab:purple", lw=0.8)
        )
        ax.add_collection(PolyCollection(footprints(boxes[-1]), color="tab:purple", alpha=0.7))
        ax.plot([], [], "s", color="tab:purple", label=f"{boxes.shape[1]} forklifts")


def footprints(boxes: np.ndarray) -> np.ndarray:
    """``(F, 4, 2)`` corners of ``(F, 5)`` footprints ``[x, y, yaw, length, width]``."""
    x, y, yaw, length, width = boxes.T
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    u = np.array([1.0, -1.0, -1.0, 1.0])[None, :] * (length / 2)[:, None]
    v = np.array([1.0, 1.0, -1.0, -1.0])[None, :] * (width / 2)[:, None]
    return np.stack([x[:, None] + c * u - s * v, y[:, None] + s * u + c * v], axis=-1)
