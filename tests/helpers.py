"""Small synthetic worlds and exact geometric references for tests.

The worlds are tiny and hand-made so that expected answers can be worked out on paper;
the references (:func:`exact_ranges`, :func:`disc_clearance`) are plain numpy geometry
that the simulator and ray casters are checked against.
"""

from __future__ import annotations

import dataclasses
import gzip
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from worlds.grid import OccupancyGrid
from worlds.se2 import Pose2, wrap_angle
from worlds.world import Box, World

if TYPE_CHECKING:
    import pytest

    from quality.maps.vae_net import VAEConfig

# Wall thickness of the synthetic rooms (m).
WALL_M = 0.2


def room_walls(width_m: float, height_m: float, thickness_m: float = WALL_M) -> tuple[Box, ...]:
    """Four walls lining the inside of the bounds ``[0, width] x [0, height]``."""
    t = thickness_m
    return (
        Box(width_m / 2.0, t / 2.0, 0.0, width_m, t, "wall"),
        Box(width_m / 2.0, height_m - t / 2.0, 0.0, width_m, t, "wall"),
        Box(t / 2.0, height_m / 2.0, 0.0, t, height_m, "wall"),
        Box(width_m - t / 2.0, height_m / 2.0, 0.0, t, height_m, "wall"),
    )


def box_world() -> World:
    """A 10 x 8 m room with 0.2 m walls and four boxes, two of them rotated.

    The free interior is ``[0.2, 9.8] x [0.2, 7.8]``. The line ``y = 4`` is clear from
    wall to wall, so a beam along it from ``x`` meets the east wall at ``9.8 - x``.

    Obstacles (centre, size, yaw): a shelf at (3, 2), 2.0 x 0.6, 0; a pallet at (7, 2),
    1 x 1, pi/4 (a diamond reaching y = 2 + sqrt(0.5)); a shelf at (5, 6), 1.5 x 0.5, 0.3;
    a column at (2, 6), 0.4 x 0.4, 0.
    """
    return World(
        name="box_world",
        bounds=(0.0, 0.0, 10.0, 8.0),
        obstacles=(
            *room_walls(10.0, 8.0),
            Box(3.0, 2.0, 0.0, 2.0, 0.6, "shelf"),
            Box(7.0, 2.0, np.pi / 4.0, 1.0, 1.0, "pallet"),
            Box(5.0, 6.0, 0.3, 1.5, 0.5, "shelf"),
            Box(2.0, 6.0, 0.0, 0.4, 0.4, "column"),
        ),
        waypoints={
            "start": Pose2(1.0, 4.0, 0.0),
            "mid": Pose2(5.0, 4.0, np.pi / 2.0),
            "goal": Pose2(9.0, 4.0, np.pi),
        },
        routes={"tour": ("start", "mid", "goal")},
        pairs=(("start", "goal"),),
    )


def open_world(width_m: float = 30.0, height_m: float = 10.0) -> World:
    """Bounds without a single obstacle: every beam is a no-return, no pose collides."""
    return World(
        name="open_world",
        bounds=(0.0, 0.0, width_m, height_m),
        waypoints={"origin": Pose2(1.0, height_m / 2.0, 0.0)},
    )


def scattered_world(
    n_boxes: int = 60, size_m: tuple[float, float] = (40.0, 30.0), seed: int = 0
) -> World:
    """A walled room with randomly placed, randomly rotated boxes (they may overlap).

    Args:
        n_boxes: Number of boxes besides the four walls.
        size_m: Room width and height (m).
        seed: Seed of the placement.
    """
    rng = np.random.default_rng(seed)
    w, h = size_m
    margin = 2.5  # keeps every rotated box (half-diagonal < 2.3 m) inside the bounds
    boxes = [
        Box(
            float(rng.uniform(margin, w - margin)),
            float(rng.uniform(margin, h - margin)),
            float(rng.uniform(-np.pi, np.pi)),
            float(rng.uniform(0.5, 4.0)),
            float(rng.uniform(0.3, 2.0)),
            "box",
        )
        for _ in range(n_boxes)
    ]
    return World(name="scattered", bounds=(0.0, 0.0, w, h), obstacles=(*room_walls(w, h), *boxes))


def free_poses(
    world: World, n: int, clearance_m: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """``(n, 3)`` random poses whose centres are at least ``clearance_m`` from every box."""
    x0, y0, x1, y1 = world.bounds
    out = np.zeros((0, 3))
    while len(out) < n:
        q = np.column_stack(
            [
                rng.uniform(x0, x1, 4 * n),
                rng.uniform(y0, y1, 4 * n),
                rng.uniform(-np.pi, np.pi, 4 * n),
            ]
        )
        ok = disc_clearance(world, q[:, :2], 0.0) >= clearance_m
        out = np.concatenate([out, q[ok]])
    return out[:n]


def exact_ranges(
    world: World, poses: ArrayLike, angles_rad: ArrayLike, max_range_m: float
) -> NDArray[np.float64]:
    """Exact 2D ray / oriented-box intersection by the slab method.

    Args:
        world: Its obstacles are the targets.
        poses: ``(N, 3)`` ray origins and headings, world frame.
        angles_rad: ``(B,)`` beam angles relative to the heading.
        max_range_m: Hits farther than this are no-returns.

    Returns:
        ``(N, B)`` ranges (m), ``inf`` for no hit within ``max_range_m``. Origins inside
        a box get range 0 for every beam.
    """
    q = np.asarray(poses, dtype=float).reshape(-1, 3)
    a = q[:, 2:3] + np.asarray(angles_rad, dtype=float)[None, :]  # (N, B)
    dx, dy = np.cos(a), np.sin(a)
    best = np.full(a.shape, np.inf)
    for b in world.box_array():
        c, s = np.cos(b[2]), np.sin(b[2])
        ox, oy = (q[:, 0] - b[0])[:, None], (q[:, 1] - b[1])[:, None]
        u0, v0 = c * ox + s * oy, -s * ox + c * oy  # origin in the box frame
        du, dv = c * dx + s * dy, -s * dx + c * dy  # direction in the box frame
        with np.errstate(divide="ignore", invalid="ignore"):
            tu = np.stack([(-b[3] / 2 - u0) / du, (b[3] / 2 - u0) / du])
            tv = np.stack([(-b[4] / 2 - v0) / dv, (b[4] / 2 - v0) / dv])
        t_in = np.maximum(tu.min(axis=0), tv.min(axis=0))
        t_out = np.minimum(tu.max(axis=0), tv.max(axis=0))
        t_hit = np.where(t_in >= 0.0, t_in, 0.0)  # an origin inside the box hits at 0
        hit = (t_out >= t_in) & (t_out >= 0.0) & (t_hit <= max_range_m)
        best = np.where(hit & (t_hit < best), t_hit, best)
    return best


def disc_clearance(world: World, points_xy: ArrayLike, radius_m: float) -> NDArray[np.float64]:
    """Signed clearance of discs from the obstacles: negative where a disc overlaps one.

    Args:
        world: Its obstacles.
        points_xy: ``(M, 2)`` disc centres, world frame.
        radius_m: Disc radius (m).

    Returns:
        ``(M,)`` distance from each disc to the nearest box (m): the exact signed
        distance of the centre to the box minus the radius; ``inf`` without obstacles.
    """
    pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    best = np.full(len(pts), np.inf)
    for b in world.box_array():
        c, s = np.cos(b[2]), np.sin(b[2])
        dx, dy = pts[:, 0] - b[0], pts[:, 1] - b[1]
        u = np.abs(c * dx + s * dy) - b[3] / 2.0
        v = np.abs(-s * dx + c * dy) - b[4] / 2.0
        outside = np.hypot(np.maximum(u, 0.0), np.maximum(v, 0.0))
        inside = np.minimum(np.maximum(u, v), 0.0)
        best = np.minimum(best, outside + inside)
    return best - radius_m


def random_track(rng: np.random.Generator, n: int) -> NDArray[np.float64]:
    """A smooth random 2D drive: forward steps of 5-15 cm, small turns."""
    yaw = np.cumsum(rng.normal(0.0, 0.1, n))
    step = rng.uniform(0.05, 0.15, n)
    x = np.cumsum(step * np.cos(yaw))
    y = np.cumsum(step * np.sin(yaw))
    return np.column_stack([x, y, wrap_angle(yaw)])


def noisy_estimate(rng: np.random.Generator, gt: NDArray[np.float64]) -> NDArray[np.float64]:
    """Ground truth plus a slow bias and per-pose noise, heading wrapped."""
    n = len(gt)
    drift = np.linspace(0.0, 1.0, n)[:, None] * np.array([0.3, -0.2, 0.15])
    est = gt + drift + rng.normal(0.0, [0.03, 0.03, 0.02], (n, 3))
    est[:, 2] = wrap_angle(est[:, 2])
    return est


def ell_world() -> World:
    """box_world with an L-shaped route ``ell``: east along y = 4, then south-east to (9, 1)."""
    w = box_world()
    return dataclasses.replace(
        w,
        waypoints={**w.waypoints, "east": Pose2(9.0, 1.0, -np.pi / 2.0)},
        routes={"ell": ("start", "mid", "goal", "east")},
    )


def write_tiny_bounds(folder: Path) -> Path:
    """A regression bounds file with one fast, unrecorded scenario on :func:`ell_world`,
    three seeds."""
    world_file = ell_world().save(folder / "room.yaml")
    doc = {
        "seeds": 3,
        "tolerance": {"relative": 0.1, "absolute_m": 0.0},
        "scenarios": {
            "room": {
                "config": {
                    "world": str(world_file),
                    "seed": 2,
                    "lidar": {"beams": 90},
                    "mcl": {"min_particles": 200, "max_particles": 300},
                }
            }
        },
    }
    path = folder / "bounds.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def room_grid() -> OccupancyGrid:
    """:func:`box_world` at 0.1 m: 100 x 80 cells, 2-cell walls, four obstacles."""
    return OccupancyGrid.from_world(box_world(), 0.1)


def tiny_vae_config(**changes: object) -> VAEConfig:
    """A map VAE that trains in a fraction of a second per epoch on :func:`room_grid`."""
    from quality.maps.vae_net import VAEConfig  # torch: imported only by the tests that train

    params: dict[str, object] = {
        "patch_size": 16,
        "stride": 4,
        "train_stride": 4,
        "latent_dim": 4,
        "channels": (4, 8),
        "epochs": 2,
        "batch_size": 64,
        "learning_rate": 1e-2,
    }
    return VAEConfig(**{**params, **changes})


def building_grid() -> OccupancyGrid:
    """A small real-map-like grid at 0.1 m (14 x 8 m): mostly unknown space, two free rooms
    joined by a 1.6 m corridor, walls of occupied cells except an open frontier on the
    right room's top side (free meets unknown directly, as along a map's laser fan), and a
    free island (4 x 0.6 m) in the unknown space that nothing reaches."""
    from scipy import ndimage

    from worlds.grid import FREE, OCCUPIED, UNKNOWN

    free = np.zeros((80, 140), bool)
    free[10:40, 10:60] = True  # room A: x 1..6 m, y 1..4 m
    free[17:33, 60:100] = True  # corridor: x 6..10 m, y 1.7..3.3 m
    free[10:60, 100:130] = True  # room B: x 10..13 m, y 1..6 m
    island = np.zeros_like(free)
    island[70:76, 20:60] = True
    walls = ndimage.binary_dilation(free, np.ones((3, 3), bool)) & ~free
    walls[60, 100:130] = False  # room B's top: a frontier to unknown space
    cells = np.full(free.shape, UNKNOWN, np.int8)
    cells[free | island] = FREE
    cells[walls] = OCCUPIED
    return OccupancyGrid(cells, 0.1)


NO_RETURN_M = 81.83


def square_room_log(
    path: Path, scans: int = 40, side_m: float = 6.0, beams: int = 91, lines: int | None = None
) -> Path:
    """A CARMEN log of a robot circling inside an empty square room ``[0, side_m]^2``.

    Ranges are exact distances to the walls (but for a few no-returns) along beams spread
    evenly over 180 degrees
    (right to left, as in the shared logs); poses go round a circle of radius
    ``side_m / 4`` about the centre, facing it. ``lines`` keeps only the first
    lines (a truncated file); a ``.gz`` suffix writes it gzipped.
    """
    k = np.arange(scans)
    phase = 2.0 * np.pi * k / scans
    centre, radius = side_m / 2.0, side_m / 4.0
    poses = np.stack(
        [centre + radius * np.cos(phase), centre + radius * np.sin(phase), phase + np.pi],
        axis=1,
    )
    heading = poses[:, 2, None] + np.linspace(-np.pi / 2, np.pi / 2, beams)[None, :]
    c, s = np.cos(heading), np.sin(heading)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (side_m - poses[:, 0, None]) / c, -poses[:, 0, None] / c)
        ty = np.where(s > 0, (side_m - poses[:, 1, None]) / s, -poses[:, 1, None] / s)
    ranges = np.minimum(np.abs(tx), np.abs(ty))
    # Every 30th beam is a no-return, coded as the SICK's 81.83 m like the real logs (the
    # reader takes the log's largest reading as the no-return code).
    ranges[:, ::30] = NO_RETURN_M
    text = ["PARAM robot_frontlaser_offset 0.0 nohost 0"]
    for i, (r, p) in enumerate(zip(ranges, poses, strict=True)):
        pose = " ".join(f"{v:.6f}" for v in p)
        values = " ".join(f"{v:.4f}" for v in r)
        text.append(f"FLASER {beams} {values} {pose} {pose} {i:.1f} host {i:.1f}")
        text.append(f"ODOM {pose} 0 0 0 0 host 0")
    body = "\n".join(text[:lines] if lines is not None else text) + "\n"
    if path.suffix == ".gz":
        with gzip.open(path, "wt") as fh:
            fh.write(body)
    else:
        path.write_text(body)
    return path


def random_free_poses(
    grid: OccupancyGrid, n: int, rng: np.random.Generator, clearance_m: float = 0.3
) -> NDArray[np.float64]:
    """``n`` poses uniformly over cells at least ``clearance_m`` from the nearest obstacle
    (0.3 m: where a 0.25 m robot fits, as a robot would stand), uniform yaw."""
    iy, ix = np.nonzero(grid.distance_field >= clearance_m)
    pick = rng.choice(len(ix), size=n, replace=False)
    jitter = rng.uniform(-0.5, 0.5, size=(n, 2))
    xy = grid.cell_to_world(np.stack([ix[pick], iy[pick]], axis=-1) + jitter)
    return np.c_[xy, rng.uniform(-np.pi, np.pi, n)]


def hide_gym_namespace(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make ``import gym`` fail, as without OpenAI Gym installed.

    On pytest's path ``tests/gym`` is a namespace package ``gym``, which
    Stable-Baselines3's ``save`` takes for OpenAI Gym (it then reads its missing version).
    """
    import sys

    monkeypatch.setitem(sys.modules, "gym", None)


class DeadReckoning:
    """A user's localiser, for the import-string tests (``helpers:DeadReckoning``): the reset
    pose carried forward by odometry; it ignores the scans.

    Args:
        grid: The map (unused).
        lidar: The lidar (unused).
        rng: The run's localiser stream (unused: the estimate is deterministic).
        cov_scale: Its covariance is the reset covariance times this (an option).
    """

    def __init__(self, grid, lidar, *, rng, cov_scale: float = 1.0) -> None:
        self.cov_scale = cov_scale
        self._start = np.zeros(3)
        self._cov = np.zeros((3, 3))
        self._odom0: NDArray[np.float64] | None = None
        self._odom = np.zeros(3)

    def reset(self, pose, cov) -> None:
        self._start = np.asarray(pose, dtype=float).reshape(3)
        self._cov = np.asarray(cov, dtype=float) * self.cov_scale
        self._odom0 = None

    def update_odometry(self, odom_pose) -> None:
        self._odom = np.asarray(odom_pose, dtype=float).reshape(3)
        if self._odom0 is None:
            self._odom0 = self._odom

    def update_scan(self, scan) -> bool:
        return True

    def estimate(self):
        from worlds.se2 import compose, relative

        return compose(self._start, relative(self._odom0, self._odom)).reshape(3), self._cov


class NotALocaliser:
    """Has ``reset`` and ``estimate`` but no odometry or scan update."""

    def __init__(self, grid, lidar, *, rng) -> None:
        pass

    def reset(self, pose, cov) -> None:
        pass

    def estimate(self):
        return np.zeros(3), np.zeros((3, 3))


def tiny_sweep(world_file: Path, name: str = "tiny", seeds: int = 2) -> dict:
    """A sweep spec over two risk weights on a saved :func:`box_world`: ``2 * seeds``
    distinct runs of under a second each (the shortest runs serve both weights)."""
    return {
        "name": name,
        "base": {
            "world": str(world_file),
            "seeds": seeds,
            "lidar": {"max_range_m": 4.0},
            "mcl": {"min_particles": 200, "max_particles": 300},
        },
        "grid": {"planner.weight": [0, 4]},
    }


def sweep_metrics(db_path: Path):
    """Every run's status and deterministic metrics (wall-clock ones aside) in a sweep
    database, a pandas frame by run key, rows in key order."""
    import sqlite3

    import pandas as pd

    from testbed.sweeps.db import METRIC_NAMES, WALL_CLOCK_METRICS

    cols = ", ".join(["key", "status", *(m for m in METRIC_NAMES if m not in WALL_CLOCK_METRICS)])
    with sqlite3.connect(db_path) as con:
        return pd.read_sql(f"SELECT {cols} FROM runs ORDER BY key", con).set_index("key")


# Walkers sampled like the UCY files (2.5 Hz), for maps of dynamics.
WALKER_PERIOD_S = 0.4


def walker_lane(
    start: ArrayLike,
    heading: float,
    speed: float,
    people: int,
    length_m: float,
    first_id: int,
    rng: np.random.Generator,
    spacing_s: float = 5.0,
    jitter_m: float = 0.02,
) -> tuple[NDArray, NDArray, NDArray]:
    """``people`` walkers along a straight lane, one every ``spacing_s``: times, ids, xy."""
    steps = int(length_m / speed / WALKER_PERIOD_S) + 1
    k = np.arange(steps) * WALKER_PERIOD_S
    direction = np.array([np.cos(heading), np.sin(heading)])
    t = (np.arange(people)[:, None] * spacing_s + k[None, :]).reshape(-1)
    ids = np.repeat(np.arange(people) + first_id, steps)
    xy = np.asarray(start, dtype=float) + (np.tile(k, people) * speed)[:, None] * direction
    return t, ids, xy + rng.normal(0.0, jitter_m, xy.shape)


def combine_lanes(*lanes: tuple[NDArray, NDArray, NDArray]) -> tuple[NDArray, NDArray, NDArray]:
    """The rows of several :func:`walker_lane` results as one set of tracks."""
    t, ids, xy = (np.concatenate(parts) for parts in zip(*lanes, strict=True))
    return t, ids, xy
