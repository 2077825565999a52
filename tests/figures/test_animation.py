"""The run's GIF: one frame per shown step, what moves drawn where it is."""

import numpy as np
from helpers import box_world
from PIL import Image

from testbed.figures import animation
from testbed.figures.animation import animate_run
from testbed.sim.records import ActorTracks
from worlds.grid import OccupancyGrid


def _run(steps):
    t = np.arange(steps) * 0.1
    x = np.linspace(1.0, 9.0, steps)
    poses = np.column_stack([x, np.full(steps, 4.0), np.zeros(steps)])
    scans = [np.array([[p[0] + 1.0, 6.0], [p[0], 7.5]]) for p in poses]
    people = np.full((steps, 2, 2), np.nan)
    people[:, 0] = [5.0, 2.0]  # one person standing; the other never there
    boxes = np.tile([[8.0, 6.5, 0.3, 2.0, 1.0]], (steps, 1, 1))
    return t, poses, scans, ActorTracks(people, np.full(2, 0.35), boxes)


def _pixels(gif, k):
    gif.seek(k)
    return np.asarray(gif.convert("RGB")).astype(int)


def test_the_gif_has_a_frame_per_step_and_the_robot_moves_in_it(tmp_path):
    world = box_world()
    grid = OccupancyGrid.from_world(world, 0.05)
    t, poses, scans, actors = _run(40)
    out = animate_run(world, grid, t, poses, poses, scans, tmp_path / "run.gif", actors, 0.3)
    with Image.open(out) as gif:
        assert gif.n_frames == 40 and gif.info["loop"] == 0
        first, last = _pixels(gif, 0), _pixels(gif, 39)
    changed = np.abs(first - last).sum(axis=-1) > 0
    cols = np.flatnonzero(changed.any(axis=0))
    # The robot drove 8 m of the 10 m world: what changed spans most of the width.
    assert cols.max() - cols.min() > 0.6 * first.shape[1]


def test_a_long_run_is_shown_in_at_most_max_frames(tmp_path, monkeypatch):
    monkeypatch.setattr(animation, "MAX_FRAMES", 10)
    world = box_world()
    grid = OccupancyGrid.from_world(world, 0.1)
    t, poses, scans, _ = _run(25)
    out = animate_run(world, grid, t, poses, poses, scans, tmp_path / "run.gif")
    with Image.open(out) as gif:
        assert gif.n_frames == 9  # every third step: 0, 3, ..., 24
