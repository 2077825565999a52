"""Small synthetic worlds and exact geometric references for tests.

The worlds are tiny and hand-made so that expected answers can be worked out on paper;
the references (:func:`exact_ranges`, :func:`disc_clearance`) are plain numpy geometry
that the simulator and ray casters are checked against.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from worlds.grid import OccupancyGrid
from worlds.se2 import Pose2, wrap_angle
from worlds.world import Box, World

if TYPE_CHECKING:
    from quality.map_vae import VAEConfig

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
    """A regression bounds file with one fast, unrecorded scenario on :func:`ell_world`."""
    world_file = ell_world().save(folder / "room.yaml")
    doc = {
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
    """A map VAE that trains in a fraction of a second per epoch on :func:`room_grid`.

    One thread: the test machine is shared, and oversubscribed torch threads crawl.
    """
    from quality.map_vae import VAEConfig  # torch: imported only by the tests that train

    params: dict[str, object] = {
        "patch_size": 16,
        "stride": 4,
        "train_stride": 4,
        "latent_dim": 4,
        "channels": (4, 8),
        "epochs": 2,
        "batch_size": 64,
        "learning_rate": 1e-2,
        "threads": 1,
    }
    return VAEConfig(**{**params, **changes})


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
