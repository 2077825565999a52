"""Closed-loop real-time factor: simulator + 360-beam lidar at 10 Hz + MCL with 2000 particles.

The robot drives the shipped warehouse's default route on its MCL estimate for a fixed
stretch of simulated time, with KLD-sampling pinned to 2000 particles. The baseline is the
same loop with the textbook per-particle sensor model (``bench_mcl.textbook_loop``) swapped
into the filter, over a shorter stretch. Run with ``make bench``; the aim is >= 20x.
"""

import dataclasses

import numpy as np
from bench_mcl import textbook_loop
from rich.console import Console
from rich.table import Table

import testbed.localisation.mcl
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.config import MCLConfig
from worlds import OccupancyGrid

PARTICLES = 2000
SIMULATED_S = 120.0
BASELINE_SIMULATED_S = 10.0
TARGET_RTF = 20.0


def textbook_kernel(table, resolution_m, poses_grid, points_sensor):
    """``scan_log_likelihoods``'s contract, one particle at a time (grid frame in)."""
    h, w = table.shape[0] - 2, table.shape[1] - 2
    grid = OccupancyGrid(np.zeros((h, w), dtype=np.int8), resolution_m)
    return textbook_loop(table, grid, poses_grid, points_sensor)


def run(simulated_s):
    config = ExperimentConfig(
        mcl=MCLConfig(min_particles=PARTICLES, max_particles=PARTICLES),
    )
    config = dataclasses.replace(
        config, control=dataclasses.replace(config.control, max_time_s=simulated_s)
    )
    result = run_experiment(config)
    assert result.outcome in ("timed_out", "reached"), result.outcome
    return result.duration_s / result.wall_s, result.summary().ape_rmse_m


def main():
    run(5.0)  # compile the kernels, warm the caches
    rtf, rmse = run(SIMULATED_S)
    fast_kernel = testbed.localisation.mcl.scan_log_likelihoods
    testbed.localisation.mcl.scan_log_likelihoods = textbook_kernel
    try:
        base_rtf, _ = run(BASELINE_SIMULATED_S)
    finally:
        testbed.localisation.mcl.scan_log_likelihoods = fast_kernel
    out = Table(title=f"closed loop, warehouse, 360 beams at 10 Hz, {PARTICLES} particles")
    for col in ("loop", "simulated s", "real-time factor", "vs textbook sensor model"):
        out.add_column(col, justify="left" if col == "loop" else "right")
    out.add_row(
        "textbook per-particle sensor model",
        f"{BASELINE_SIMULATED_S:g}",
        f"{base_rtf:.1f}x",
        "1.0x",
    )
    out.add_row(
        "testbed (numba kernels)", f"{SIMULATED_S:g}", f"{rtf:.1f}x", f"{rtf / base_rtf:.1f}x"
    )
    Console(width=120).print(out)
    verdict = "meets" if rtf >= TARGET_RTF else "misses"
    Console(width=120).print(
        f"real-time factor {rtf:.1f}x {verdict} the {TARGET_RTF:g}x aim (APE rmse {rmse:.3f} m)"
    )


if __name__ == "__main__":
    main()
