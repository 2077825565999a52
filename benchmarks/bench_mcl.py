"""MCL update cost: the numba likelihood-field kernel against a textbook loop, and the full
update against the kernel alone and against today's update.

Same map, particles and scan, one process. The sensor reference is the per-particle loop
of Probabilistic Robotics (table 6.3) with numpy over the beams of each particle; a fully
vectorised numpy gather is shown too. The full ``update()`` (motion, sensor, recovery
averages, estimate, resampling with KLD-sampling) is timed against the kernel alone
(``log_likelihoods``; the aim is within 2x) and against the update of before issue 18
(``reference_mcl.TodayMCL``, the same numbers bit for bit), and the kernel against
today's kernel (``reference_mcl.today_scan_log_likelihoods``), in CPU time, in turns,
median of 3 rounds. The same two updates with the ``cluster`` estimate (the heaviest
cluster's mean) are shown for information, and the pieces of one update timed alone.
Run with ``make bench``.
"""

import numpy as np
from reference_mcl import TodayMCL, today_scan_log_likelihoods
from rich.console import Console
from rich.table import Table
from timing import best_seconds, cpu_clock, load_note, median_ratio, median_seconds, rounds_of

from testbed.localisation.clustering import _residuals, weighted_pose_stats
from testbed.localisation.config import MCLConfig
from testbed.localisation.mcl import MonteCarloLocalizer
from testbed.localisation.resampling import draw_indices, kld_count, shuffled_gather
from testbed.localisation.sensor_model import scan_log_likelihoods
from testbed.localisation.weights import weigh
from testbed.sim.motion import move_particles, sample_odometry_motion
from testbed.sim.simulator import Simulator
from worlds import LidarSpec, OccupancyGrid
from worlds.catalog import resolve_world

WORLD = "warehouse"
PARTICLES = 2000
BEAMS = 60
REPEATS = 5
# The full update() should cost at most this many times the sensor kernel alone.
UPDATE_TARGET = 2.0


def textbook_loop(table, grid, poses, points):
    """One particle at a time: transform its end points, look them up, sum the logs."""
    h, w = table.shape[0] - 2, table.shape[1] - 2
    out = np.empty(len(poses))
    for i, (x, y, yaw) in enumerate(grid.poses_to_grid_frame(poses)):
        c, s = np.cos(yaw), np.sin(yaw)
        gx = np.clip((x + c * points[:, 0] - s * points[:, 1]) / grid.resolution_m, -1, w)
        gy = np.clip((y + s * points[:, 0] + c * points[:, 1]) / grid.resolution_m, -1, h)
        out[i] = table[np.floor(gy).astype(int) + 1, np.floor(gx).astype(int) + 1].sum()
    return out


def numpy_gather(table, grid, poses, points):
    """All particles and beams at once with (N, B) temporaries."""
    h, w = table.shape[0] - 2, table.shape[1] - 2
    p = grid.poses_to_grid_frame(poses)
    c, s = np.cos(p[:, 2:3]), np.sin(p[:, 2:3])
    gx = np.clip((p[:, :1] + c * points[:, 0] - s * points[:, 1]) / grid.resolution_m, -1, w)
    gy = np.clip((p[:, 1:2] + s * points[:, 0] + c * points[:, 1]) / grid.resolution_m, -1, h)
    return table[np.floor(gy).astype(int) + 1, np.floor(gx).astype(int) + 1].sum(axis=1)


def update_pieces(filt, scan, one_update):
    """CPU seconds of the pieces of one update, each timed alone on the filter's own inputs
    after a few updates (what an update spends where; the pieces add up to less than the
    update, whose calls run after the kernel has evicted the caches)."""
    for _ in range(3):
        one_update()
    p, n, rng = filt._particles.copy(), filt.n_particles, np.random.default_rng(1)
    points, trig = filt._beam_points(scan), np.empty((2, n))
    log_lik = scan_log_likelihoods(filt._table, filt.grid.resolution_m, p, points, trig)
    weights = weigh(filt._log_w, log_lik, 1.0, False)[0][2]
    e = rng.standard_normal((n, 3))
    r, r_weighted = _residuals(p, np.array([1.0, 2.0, 0.3]), weights)
    drawn = draw_indices(weights, n, "systematic", rng)
    pieces = {
        "whole update()": one_update,
        "sensor kernel inside update() (cos, sin kept)": lambda: scan_log_likelihoods(
            filt._table, filt.grid.resolution_m, p, points, trig
        ),
        "motion": lambda: sample_odometry_motion(p, (0.1, 0.3, 0.05), filt._noise, rng),
        "  numpy's normal draws (bit for bit: fixed)": lambda: rng.standard_normal((n, 3)),
        "  compiled pass (sincos, arithmetic, wrap)": lambda: move_particles(
            p, e, 0.1, 0.3, 0.05, *(0.1,) * 3
        ),
        "weights (prior, evidence, normalised)": lambda: weigh(filt._log_w, log_lik, 1.0, False),
        "estimate (weighted mean, covariance)": lambda: weighted_pose_stats(
            p, weights, trig[0], trig[1]
        ),
        "  of which BLAS (4 dots, 1 matmul: fixed)": lambda: (
            [float(weights @ v) for v in (trig[0], trig[1], p[:, 0], p[:, 1])],
            r_weighted.T @ r,
        ),
        "resampling, KLD": lambda: filt._resample(weights),
        "  systematic draw (MT19937 + walk)": lambda: draw_indices(weights, n, "systematic", rng),
        "  permutation + gather": lambda: shuffled_gather(p, drawn, rng),
        "  KLD count": lambda: kld_count(p, filt.config),
    }
    return [(name, best_seconds(fn, 50, cpu_clock)) for name, fn in pieces.items()]


def main():
    world = resolve_world(WORLD)
    grid = OccupancyGrid.from_world(world, 0.05)
    spec = LidarSpec(beams=360)
    start = world.route_poses()[0]
    with Simulator(world, lidar=spec, seed=0) as sim:
        sim.reset(start)
        scan = sim.scan()
    config = MCLConfig(min_particles=PARTICLES, max_particles=PARTICLES, max_beams=BEAMS)
    mcl = MonteCarloLocalizer(grid, spec, config, rng=np.random.default_rng(0))
    mcl.init_pose(start, np.diag([0.3**2, 0.3**2, 0.1**2]))
    poses = mcl.particles
    points = mcl._beam_points(scan)
    table = mcl._table
    fast = mcl.log_likelihoods(poses, scan)  # compile (or load the cache) before timing
    np.testing.assert_allclose(textbook_loop(table, grid, poses, points), fast, rtol=1e-9)
    np.testing.assert_allclose(numpy_gather(table, grid, poses, points), fast, rtol=1e-9)

    rows = [
        (
            "textbook per-particle loop",
            best_seconds(lambda: textbook_loop(table, grid, poses, points), 2, cpu_clock),
        ),
        (
            "numpy (N, B) gather",
            best_seconds(lambda: numpy_gather(table, grid, poses, points), REPEATS, cpu_clock),
        ),
    ]

    def updater(cls, cfg=config, keep=None):
        filt = cls(grid, spec, cfg, rng=np.random.default_rng(0))
        if keep is not None:
            keep.append(filt)
        filt.init_pose(start, np.diag([0.3**2, 0.3**2, 0.1**2]))
        odom = start.copy()
        filt.update(odom, scan)

        def one_update():
            odom[0] += 0.3  # past update_min_d, so the whole filter runs every call
            filt.update(odom, scan)

        one_update()  # compile (or load the caches) before timing
        return one_update

    clustered = MCLConfig(
        min_particles=PARTICLES, max_particles=PARTICLES, max_beams=BEAMS, estimate="cluster"
    )
    poses_grid = np.ascontiguousarray(grid.poses_to_grid_frame(poses))
    res = grid.resolution_m
    np.testing.assert_array_equal(today_scan_log_likelihoods(table, res, poses_grid, points), fast)
    times = rounds_of(
        [
            lambda: mcl.log_likelihoods(poses, scan),
            updater(TodayMCL),
            updater(MonteCarloLocalizer),
            lambda: today_scan_log_likelihoods(table, res, poses_grid, points),
            updater(TodayMCL, clustered),
            updater(MonteCarloLocalizer, clustered),
        ],
        repeats=REPEATS,
        clock=cpu_clock,
    )
    rows.append(("today's numba kernel (before issue 18)", median_seconds(times, 3)))
    rows.append(("MonteCarloLocalizer.log_likelihoods (numba kernel)", median_seconds(times, 0)))
    rows.append(("today's full update() (before issue 18)", median_seconds(times, 1)))
    rows.append(("full update() incl. resampling, KLD, estimate", median_seconds(times, 2)))
    rows.append(("today's full update(), estimate: cluster", median_seconds(times, 4)))
    rows.append(("full update(), estimate: cluster", median_seconds(times, 5)))
    kernel_ratio = median_ratio(times, 2, 0)
    speedup = median_ratio(times, 1, 2)
    kernel_speedup = median_ratio(times, 3, 0)
    cluster_ratio = median_ratio(times, 5, 0)
    cluster_speedup = median_ratio(times, 4, 5)
    baseline = rows[0][1]
    n_beams = len(points)
    table_out = Table(title=f"MCL update, {PARTICLES} particles x {n_beams} beams, {WORLD}")
    for col in ("method", "us / particle", "M particle-beams/s", "speed-up vs textbook"):
        table_out.add_column(col, justify="right" if col != "method" else "left")
    for name, seconds in rows:
        table_out.add_row(
            name,
            f"{seconds / PARTICLES * 1e6:.2f}",
            f"{PARTICLES * n_beams / seconds / 1e6:.0f}",
            f"{baseline / seconds:.0f}x",
        )
    console = Console(width=120)
    console.print(table_out)
    verdict = "meets" if kernel_ratio <= UPDATE_TARGET else "misses"
    console.print(
        f"ACCEPTANCE MCL full update() / kernel alone: {kernel_ratio:.2f}x (target <= "
        f"{UPDATE_TARGET:g}x): {verdict}; full update() vs today's: {speedup:.2f}x faster; "
        f"the kernel vs today's kernel: {kernel_speedup:.2f}x faster, same sums bit for bit "
        f"(CPU time, medians of 3 rounds, {load_note()})"
    )
    console.print(
        f"MCL full update() with estimate: cluster / kernel alone: {cluster_ratio:.2f}x; "
        f"vs today's with that estimate: {cluster_speedup:.2f}x faster (same run)"
    )
    kept = []
    one_update = updater(MonteCarloLocalizer, keep=kept)
    pieces = Table(title="one full update(), its pieces timed alone (CPU time, best of 50)")
    pieces.add_column("piece")
    pieces.add_column("us", justify="right")
    for name, seconds in update_pieces(kept[0], scan, one_update):
        pieces.add_row(name, f"{seconds * 1e6:.1f}")
    console.print(pieces)


if __name__ == "__main__":
    main()
