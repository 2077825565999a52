"""Localisers side by side: update cost per 360-beam scan and closed-loop real-time factor.

Each built-in localiser (MCL with nav2's 500-2000 particles, ICP-EKF) tracks the same
sequence of ray-cast scans along the shipped warehouse's default route, one filter update
per scan (0.3 m apart, beyond both ``update_min_d``): the cost is the time of
``update_odometry`` + ``update_scan``. Then each drives the route in closed loop for the
same simulated stretch (simulator, 360-beam lidar at 10 Hz, controller). MCL is the
baseline of both ratios; other load on the machine moves both alike.
"""

import dataclasses
import itertools

import numpy as np
from rich.console import Console
from rich.table import Table
from timing import best_seconds

from testbed.experiments.runner import localiser_rng, run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.registry import make_localiser
from worlds import LidarSpec, OccupancyGrid, Scan
from worlds.catalog import resolve_world
from worlds.raycast import raycast

LOCALISERS = ("mcl", "icp_ekf")
STEP_M = 0.3
UPDATES = 60
SIMULATED_S = 60.0


def track(world, lidar):
    """``(K, 3)`` poses every STEP_M along the default route and their scans."""
    route = world.route_poses(None)
    poses = []
    for a, b in itertools.pairwise(route):
        n = max(1, int(np.hypot(*(b[:2] - a[:2])) / STEP_M))
        yaw = np.arctan2(b[1] - a[1], b[0] - a[0])
        for t in np.arange(n) / n:
            poses.append([*(a[:2] + t * (b[:2] - a[:2])), yaw])
    poses = np.array(poses[:UPDATES])
    grid = OccupancyGrid.from_world(world, 0.05)
    ranges = lidar.corrupt(raycast(grid, poses, lidar), np.random.default_rng(0))
    return grid, poses, [Scan(r, lidar.angles()) for r in ranges]


def update_cost_us(name, grid, poses, scans):
    config = ExperimentConfig(localiser={"name": name})
    loc = make_localiser(config, grid, localiser_rng(0))  # map tables built once, not timed

    def run():
        loc.reset(poses[0], config.init_cov)
        for pose, scan in zip(poses, scans, strict=True):
            loc.update_odometry(pose)
            loc.update_scan(scan)

    run()  # compile, warm caches
    return best_seconds(run) / len(poses) * 1e6


def closed_loop_rtf(name):
    config = ExperimentConfig(localiser={"name": name})
    config = dataclasses.replace(
        config, control=dataclasses.replace(config.control, max_time_s=SIMULATED_S)
    )
    result = run_experiment(config)
    return result.duration_s / result.wall_s, result.summary().ape_rmse_m


def main():
    lidar = LidarSpec()
    grid, poses, scans = track(resolve_world("warehouse"), lidar)
    rows = {}
    for name in LOCALISERS:
        cost = update_cost_us(name, grid, poses, scans)
        rtf, rmse = closed_loop_rtf(name)
        rows[name] = (cost, rtf, rmse)
    out = Table(
        title=f"localisers, warehouse, {lidar.beams} beams: {len(poses)} updates; "
        f"closed loop {SIMULATED_S:g} s simulated"
    )
    for col in ("localiser", "us per update", "vs mcl", "real-time factor", "vs mcl", "APE rmse"):
        out.add_column(col, justify="left" if col == "localiser" else "right")
    base_cost, base_rtf, _ = rows["mcl"]
    for name, (cost, rtf, rmse) in rows.items():
        out.add_row(
            name,
            f"{cost:,.0f}",
            f"{cost / base_cost:.2f}x",
            f"{rtf:.1f}x",
            f"{rtf / base_rtf:.2f}x",
            f"{rmse:.3f} m",
        )
    Console(width=120).print(out)


if __name__ == "__main__":
    main()
