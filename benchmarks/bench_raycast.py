"""Ray casting throughput: the exact caster, today's exact caster, the lookup table, PyBullet.

Same world, poses and beams, one process. Single-thread figures are measured in CPU time
(``timing.cpu_clock``: the machine is shared), in turns (median of 3 rounds), against
today's ``worlds.raycast`` kernel (before issue 18, ``reference_raycast.today_kernel``,
which returns the same ranges bit for bit); aims: the exact caster >= 1.8x, the lookup
table >= 30x. The lookup table's build (aim <= 5 s on 2 threads for the warehouse at
0.05 m and 360 bins), memory and error against the exact caster (aim p95 |dr| <= 0.15 m)
are printed below. Run with ``make bench`` (or ``python benchmarks/bench_raycast.py``).
"""

import time

import numba
import numpy as np
from reference_raycast import today_kernel
from rich.console import Console
from rich.table import Table
from timing import best_seconds, cpu_clock, load_note, median_ratio, median_seconds, rounds_of

from testbed.sim.simulator import Simulator
from worlds import LidarSpec, OccupancyGrid
from worlds.catalog import resolve_world
from worlds.raycast import raycast
from worlds.raycast_table import build_range_table

WORLD = "warehouse"
RESOLUTION_M = 0.05
N_POSES = 2000
BINS = 360
AIMS = {"exact": 1.8, "table": 30.0, "build_s": 5.0, "p95_m": 0.15}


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
    angles = spec.angles()
    res = grid.resolution_m
    today_args = (
        grid.ray_clearance,
        poses[:, 0] / res,
        poses[:, 1] / res,
        np.cos(poses[:, 2]),
        np.sin(poses[:, 2]),
        np.cos(angles),
        np.sin(angles),
        spec.max_range_m / res,
    )
    cores = numba.config.NUMBA_NUM_THREADS
    numba.set_num_threads(min(2, cores))
    build_range_table(OccupancyGrid(grid.cells[:40, :40], RESOLUTION_M), 8)  # compile
    wall0, cpu0 = time.perf_counter(), cpu_clock()
    table = build_range_table(grid, BINS)
    build_s, build_cpu_s = time.perf_counter() - wall0, cpu_clock() - cpu0
    exact = raycast(grid, poses, spec)  # compiles (or loads the cached kernels) too
    assert np.array_equal(exact * 1.0, today_kernel(*today_args) * res), "not today's ranges"
    approx = table.cast(poses, spec)

    numba.set_num_threads(1)
    times = rounds_of(
        [
            lambda: today_kernel(*today_args),
            lambda: raycast(grid, poses, spec),
            lambda: table.cast(poses, spec),
        ],
        clock=cpu_clock,
    )
    rows = [
        (
            "worlds.raycast before issue 18 (baseline), 1 thread",
            1,
            rays / median_seconds(times, 0),
            1.0,
        ),
        (
            "worlds.raycast (exact), 1 thread",
            1,
            rays / median_seconds(times, 1),
            median_ratio(times, 0, 1),
        ),
        (
            f"lookup table ({BINS} bins), 1 thread",
            1,
            rays / median_seconds(times, 2),
            median_ratio(times, 0, 2),
        ),
    ]
    today_rate = rows[0][2]
    with Simulator(world, lidar=spec) as sim:
        t = best_seconds(lambda: sim.expected_ranges(poses, num_threads=1), clock=cpu_clock)
        rows.append(("PyBullet rayTestBatch, 1 thread", 1, rays / t, rays / t / today_rate))
        # Several threads: wall time, which the load on a shared machine inflates.
        numba.set_num_threads(cores)
        t = best_seconds(lambda: raycast(grid, poses, spec))
        rows.append((f"worlds.raycast (exact), {cores} threads, wall clock", cores, rays / t, None))
        t = best_seconds(lambda: sim.expected_ranges(poses, num_threads=cores))
        rows.append((f"PyBullet rayTestBatch, {cores} threads, wall clock", cores, rays / t, None))

    out = Table(
        title=f"ray casting, {WORLD} at {RESOLUTION_M} m, {N_POSES} poses x {spec.beams} beams"
    )
    for col in ("method", "M rays/s", "M rays/s per thread", "vs today's raycast, 1 thread"):
        out.add_column(col, justify="left" if col == "method" else "right")
    for name, threads, rate, ratio in rows:
        shown = "-" if ratio is None else f"{ratio:.2f}x"
        out.add_row(name, f"{rate / 1e6:.2f}", f"{rate / threads / 1e6:.2f}", shown)
    console = Console(width=120)
    console.print(out)

    both = np.isfinite(exact) & np.isfinite(approx)
    diff = np.abs(exact[both] - approx[both])
    p95 = float(np.percentile(diff, 95))
    hits = float(np.mean(np.isfinite(exact) == np.isfinite(approx)))
    exact_ratio, table_ratio = rows[1][3], rows[2][3]
    table_vs_exact = median_ratio(times, 1, 2)

    def verdict(ok):
        return "meets" if ok else "misses"

    threads = min(2, cores)
    console.print(
        f"ACCEPTANCE exact caster: {exact_ratio:.2f}x today's single-thread rays/s (target >= "
        f"{AIMS['exact']:g}x, CPU time; same ranges bit for bit): "
        f"{verdict(exact_ratio >= AIMS['exact'])}"
    )
    console.print(
        f"ACCEPTANCE lookup table: {table_ratio:.0f}x today's raycast rays/s (target >= "
        f"{AIMS['table']:g}x; {table_vs_exact:.0f}x the exact caster): "
        f"{verdict(table_ratio >= AIMS['table'])}"
    )
    console.print(
        f"ACCEPTANCE lookup table build: {build_s:.1f} s wall on {threads} threads (target <= "
        f"{AIMS['build_s']:g} s on {threads} cores; {build_cpu_s:.1f} CPU s): "
        f"{verdict(build_s <= AIMS['build_s'])}"
    )
    console.print(
        f"ACCEPTANCE lookup table error: p95 |dr| {p95:.3f} m against the exact caster (target "
        f"<= {AIMS['p95_m']:g} m): {verdict(p95 <= AIMS['p95_m'])}; median {np.median(diff):.3f} "
        f"m, p99 {np.percentile(diff, 99):.2f} m, hit agreement {hits:.4f}, "
        f"{table.nbytes / 2**20:.0f} MiB ({load_note()})"
    )


if __name__ == "__main__":
    main()
