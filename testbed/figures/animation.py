"""A run as an animated GIF: the map, the robot (truth and estimate), its scan, the actors.

A person would rather watch a run among people than read its tables. :func:`animate_run`
draws the static map once and, for every ``every``-th step (at most :data:`MAX_FRAMES`),
redraws over it only the artists that move: the robot's
true disc and heading, the localiser's estimate, the scan's end points (world frame, as
the robot saw them), the people present (NaN centres: absent) and the forklifts'
footprints; the frames are rendered with matplotlib's Agg canvas (object API, no pyplot)
and written by Pillow (a matplotlib dependency) as one looping GIF.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, PolyCollection
from matplotlib.figure import Figure
from numpy.typing import NDArray

from testbed.figures.common import LEGEND_BELOW, draw_grid
from testbed.figures.runs import footprints
from testbed.sim.records import ActorTracks
from worlds import OccupancyGrid, World

# At most this many frames: a long run is shown faster, not in a larger file.
MAX_FRAMES = 300
# Frame rate of the GIF (frames per second of playback).
FPS = 10
# Colours of a frame's palette (GIF: at most 256).
PALETTE_COLOURS = 32
# Figure width (inches) and resolution: a few hundred kilobytes for a few hundred frames.
WIDTH_IN = 6.0
DPI = 80


def animate_run(
    world: World,
    grid: OccupancyGrid,
    t_s: NDArray[np.float64],
    pose_true: NDArray[np.float64],
    pose_est: NDArray[np.float64],
    scan_points: list[NDArray[np.float64]],
    out: str | Path,
    actors: ActorTracks | None = None,
    robot_radius_m: float = 0.3,
) -> Path:
    """Write a run as a GIF; returns its path.

    Args:
        world: The world (its bounds frame the view).
        grid: The robot's map, drawn underneath.
        t_s: ``(T,)`` times (s).
        pose_true, pose_est: ``(T, 3)`` true and estimated poses, world frame.
        scan_points: ``T`` arrays ``(B_k, 2)`` of each step's scan end points, world frame.
        out: The GIF to write.
        actors: The people's and forklifts' tracks (``T`` rows), if any.
        robot_radius_m: The robot's disc (m).
    """
    from PIL import Image

    every = max(1, -(-len(t_s) // MAX_FRAMES))
    width_m, height_m = world.size_m
    fig = Figure(figsize=(WIDTH_IN, 1.2 + WIDTH_IN * height_m / width_m), layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    draw_grid(ax, grid)
    ax.set_xlim(world.bounds[0], world.bounds[2])
    ax.set_ylim(world.bounds[1], world.bounds[3])
    (scan,) = ax.plot([], [], ".", color="tab:red", ms=2, label="scan", animated=True)
    people = EllipseCollection(
        [], [], [], units="xy", offsets=np.zeros((0, 2)), offset_transform=ax.transData,
        color="tab:orange", animated=True,
    )  # fmt: skip
    boxes = PolyCollection([], color="tab:purple", alpha=0.8, animated=True)
    (path,) = ax.plot([], [], "-", color="tab:green", lw=1.0, label="truth", animated=True)
    robot = EllipseCollection(
        [2 * robot_radius_m], [2 * robot_radius_m], [0.0], units="xy",
        offsets=pose_true[:1, :2], offset_transform=ax.transData, facecolor="none",
        edgecolor="tab:green", lw=1.5, animated=True,
    )  # fmt: skip
    (heading,) = ax.plot([], [], "-", color="tab:green", lw=1.5, animated=True)
    (estimate,) = ax.plot(
        [], [], "x", color="tab:blue", ms=7, mew=2, label="estimate", animated=True
    )
    clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", animated=True)
    for collection in (people, boxes, robot):
        ax.add_collection(collection)
    ax.plot([], [], "o", color="tab:orange", label="people")
    ax.legend(**LEGEND_BELOW)
    # The map is drawn once; each frame redraws only what moves over a copy of it (blitting).
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for k in range(0, len(t_s), every):
        x, y, yaw = pose_true[k]
        pts = scan_points[k]
        scan.set_data(pts[:, 0], pts[:, 1])
        path.set_data(pose_true[: k + 1, 0], pose_true[: k + 1, 1])
        robot.set_offsets([[x, y]])
        tip = robot_radius_m * 1.5
        heading.set_data([x, x + tip * np.cos(yaw)], [y, y + tip * np.sin(yaw)])
        estimate.set_data([pose_est[k, 0]], [pose_est[k, 1]])
        if actors is not None:
            _move_actors(people, boxes, actors, k)
        clock.set_text(f"t = {t_s[k]:.1f} s")
        canvas.restore_region(background)
        for artist in (boxes, people, scan, path, robot, heading, estimate, clock):
            ax.draw_artist(artist)
        rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())).convert("RGB")
        frames.append(rgb.quantize(PALETTE_COLOURS, Image.Quantize.FASTOCTREE, dither=0))
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(target, save_all=True, append_images=frames[1:], duration=1000 // FPS, loop=0)
    return target


def _move_actors(
    people: EllipseCollection, boxes: PolyCollection, actors: ActorTracks, k: int
) -> None:
    """Put the people present at step ``k`` and the forklifts' footprints in place."""
    xy = actors.people_xy[k]
    here = np.isfinite(xy[:, 0])
    diameters = 2.0 * actors.people_radius_m[here]
    people.set_offsets(xy[here])
    people.set_widths(diameters)
    people.set_heights(diameters)
    people.set_angles(np.zeros(len(diameters)))
    boxes.set_verts(list(footprints(actors.forklifts[k])))
