"""Ray casting throughput: ``worlds.raycast`` against PyBullet ``rayTestBatch``.

Same world, same poses, same beams, one process. Prints rays per second of each and the
ratio. Run with ``make bench`` (or ``python benchmarks/bench_raycast.py``).
"""

import numba
import numpy as np
from rich.console import Console
from rich.table import Table
from timing import best_seconds

from testbed.sim.simulator import Simulator
from worlds import LidarSpec, OccupancyGrid
from worlds.catalog import resolve_world
from worlds.raycast import raycast

WORLD = "warehouse"
RESOLUTION_M = 0.05
N_POSES = 2000


def main():
    world = resolve_world(WORLD)
    grid = OccupancyGrid.from_world(world, RESOLUTION_M)
    rng = np.random.default_rng(0)
    iy, ix = np.nonzero(grid.distance_field >= 0.3)
    pick = rng.choice(len(ix), size=N_POSES, replace=False)
    poses = np.c_[
        grid.cell_to_world(np.stack([ix[pick], iy[pick]], -1)), rng.uniform(-3, 3, N_POSES)
    ]
    spec = LidarSpec(beams=360, max_range_m=12.0)
    rays = N_POSES * spec.beams
    raycast(grid, poses[:2], spec)  # compile (or load the cached kernel) outside the timing

    cores = numba.config.NUMBA_NUM_THREADS
    rows = []
    with Simulator(world, lidar=spec) as sim:
        for threads in (1, cores):
            t = best_seconds(lambda n=threads: sim.expected_ranges(poses, num_threads=n))
            rows.append((f"PyBullet rayTestBatch, {threads} thread(s)", threads, rays / t))
    for threads in (1, cores):
        numba.set_num_threads(threads)
        t = best_seconds(lambda: raycast(grid, poses, spec))
        rows.append((f"worlds.raycast (numba), {threads} thread(s)", threads, rays / t))
    numba.set_num_threads(cores)

    baseline = {threads: rate for name, threads, rate in rows if name.startswith("PyBullet")}
    table = Table(
        title=f"ray casting, {WORLD} at {RESOLUTION_M} m, {N_POSES} poses x {spec.beams} beams"
    )
    table.add_column("method")
    table.add_column("M rays/s", justify="right")
    table.add_column("M rays/s per thread", justify="right")
    table.add_column("vs PyBullet, same threads", justify="right")
    for name, threads, rate in rows:
        table.add_row(
            name,
            f"{rate / 1e6:.2f}",
            f"{rate / threads / 1e6:.2f}",
            f"{rate / baseline[threads]:.1f}x",
        )
    Console(width=120).print(table)


if __name__ == "__main__":
    main()
