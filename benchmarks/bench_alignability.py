"""Alignability map build: the whole warehouse at 0.5 m against PyBullet scans pose by pose.

Same world, lidar and metrics, one process. The map ray casts every free cell's scan on
the grid (numba) and evaluates all layers in batches; the baseline simulates each scan
with PyBullet (``Simulator.scan`` after a reset to the pose) and calls the same metric
functions one pose at a time, on a subset of the poses, extrapolated per pose. A third row
builds the map with the grid's lookup table (``alignability.caster: table``, the table
loaded from its disk cache, or built and cached first). Run with ``make bench``.
"""

import time

import numpy as np
from rich.console import Console
from rich.table import Table
from timing import best_seconds, load_note

from quality.alignability.layers import (
    AlignabilityConfig,
    MapContext,
    build_alignability_map,
    layer_cells,
    pose_metrics,
)
from testbed.experiments.spec import ExperimentConfig
from testbed.sim.simulator import Simulator
from worlds import OccupancyGrid
from worlds.catalog import resolve_world

WORLD = "warehouse"
RESOLUTION_M = 0.5
BASELINE_POSES = 40
REPEATS = 2


def main():
    world = resolve_world(WORLD)
    grid = OccupancyGrid.from_world(world, 0.05)
    lidar = ExperimentConfig().lidar
    config = AlignabilityConfig(resolution_m=RESOLUTION_M)
    centres, free = layer_cells(grid, RESOLUTION_M)
    rng = np.random.default_rng(0)
    candidates = centres[free][rng.permutation(int(free.sum()))]
    poses = np.column_stack([candidates, np.zeros(len(candidates))])
    context = MapContext.build(grid, lidar, config)
    pose_metrics(context, poses[:2])  # compile (or load the numba cache) before timing

    amap = None

    def build():
        nonlocal amap
        amap = build_alignability_map(grid, lidar, config)

    fast_s = best_seconds(build, REPEATS)
    n_cells = int(amap.evaluated.sum())
    exact = amap
    table_config = AlignabilityConfig(resolution_m=RESOLUTION_M, caster="table")
    t0 = time.perf_counter()
    MapContext.build(grid, lidar, table_config)  # the table, from the cache or built
    table_setup_s = time.perf_counter() - t0

    def build_table():
        nonlocal amap
        amap = build_alignability_map(grid, lidar, table_config)

    table_s = best_seconds(build_table, REPEATS)
    ranks = [
        np.corrcoef(*(np.argsort(np.argsort(m.layer(name)[m.evaluated])) for m in (exact, amap)))[
            0, 1
        ]
        for name in exact.names
    ]
    with Simulator(world, lidar=lidar, seed=0) as sim:
        # The robot's disc must fit at the baseline's poses.
        poses = poses[~sim.in_collision(poses)][:BASELINE_POSES]
        t0 = time.perf_counter()
        for pose in poses:
            sim.reset(pose)
            scan = sim.scan()
            pose_metrics(context, pose[None], scan.ranges_m[None])
        slow_s = time.perf_counter() - t0
    slow_per_pose = slow_s / BASELINE_POSES
    fast_per_pose = fast_s / n_cells

    table = Table(title=f"Alignability map, {WORLD} at {RESOLUTION_M:g} m, all 8 layers")
    for col in ("method", "poses", "total (s)", "ms / pose", "speed-up vs baseline"):
        table.add_column(col, justify="right" if col != "method" else "left")
    table.add_row(
        "PyBullet scan + metrics per pose (baseline)",
        f"{BASELINE_POSES} (subset)",
        f"{slow_per_pose * n_cells:.1f} (extrapolated)",
        f"{slow_per_pose * 1e3:.2f}",
        "1x",
    )
    table.add_row(
        "build_alignability_map (grid ray cast, batched)",
        str(n_cells),
        f"{fast_s:.2f}",
        f"{fast_per_pose * 1e3:.3f}",
        f"{slow_per_pose / fast_per_pose:.0f}x",
    )
    table.add_row(
        "the same with the lookup table (caster: table)",
        str(n_cells),
        f"{table_s:.2f}",
        f"{table_s / n_cells * 1e3:.3f}",
        f"{slow_per_pose * n_cells / table_s:.0f}x",
    )
    console = Console(width=120)
    console.print(table)
    console.print(
        f"lookup table caster: {fast_s / table_s:.2f}x the exact build (wall clock, "
        f"{load_note()}); table ready in {table_setup_s:.1f} s; rank correlation of the "
        f"layers with the exact map's: min {min(ranks):.3f} over {len(ranks)} layers"
    )


if __name__ == "__main__":
    main()
