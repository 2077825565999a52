"""Closed-loop real-time factor: simulator + 360-beam lidar at 10 Hz + MCL with 2000 particles.

The robot drives the shipped warehouse's default route on its MCL estimate for a fixed
stretch of simulated time, with KLD-sampling pinned to 2000 particles. The baseline is
today's loop (before issue 18): the PyBullet lidar and the MCL update of
``reference_mcl.TodayMCL`` swapped into the runner. Against it, in the same run and in
turns (median of 3 rounds): the loop with the PyBullet lidar, with the grid lidar and
with the lookup-table lidar (``lidar.backend``). Each row's APE is printed beside it:
with the PyBullet lidar the filter's numbers are those of today's loop bit for bit; the
grid lidars see a rasterised world, so their scans, and the APE, differ a little. The
real-time factor is simulated seconds per CPU second of the drive (the loop is single-
threaded; on a shared machine wall time would mostly measure the other jobs). Aims:
>= 2x today's with the PyBullet lidar, >= 4x with the grid lidar. Run with ``make bench``.
"""

import dataclasses
import statistics
import types

from reference_mcl import TodayMCL
from rich.console import Console
from rich.table import Table
from timing import cpu_clock, load_note

import testbed.experiments.runner
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.config import MCLConfig

PARTICLES = 2000
SIMULATED_S = 60.0
ROUNDS = 3
AIMS = {"pybullet": 2.0, "grid": 4.0}


def run(simulated_s, backend, today=False):
    """``(real-time factor, APE rmse)`` of one drive."""
    config = ExperimentConfig(mcl=MCLConfig(min_particles=PARTICLES, max_particles=PARTICLES))
    config = dataclasses.replace(
        config,
        control=dataclasses.replace(config.control, max_time_s=simulated_s),
        lidar=dataclasses.replace(config.lidar, backend=backend),
    )
    runner = testbed.experiments.runner
    current, clock = runner.MonteCarloLocalizer, runner.time
    if today:
        runner.MonteCarloLocalizer = TodayMCL
    # The runner times the drive on this clock: CPU seconds of the (single-threaded) loop.
    runner.time = types.SimpleNamespace(perf_counter=cpu_clock)
    try:
        result = run_experiment(config)
    finally:
        runner.MonteCarloLocalizer, runner.time = current, clock
    assert result.outcome in ("timed_out", "reached"), result.outcome
    return result.duration_s / result.wall_s, result.summary().ape_rmse_m


def main():
    loops = [
        ("today's loop: PyBullet lidar, MCL before issue 18 (baseline)", "pybullet", True),
        ("PyBullet lidar", "pybullet", False),
        ("grid lidar (exact ray casting on the 5 cm grid)", "grid", False),
        ("table lidar (lookup table, 1 degree bins)", "table", False),
    ]
    for _, backend, today in loops:
        run(3.0, backend, today)  # compile the kernels, build the tables, warm the caches
    rounds = [[run(SIMULATED_S, b, t) for _, b, t in loops] for _ in range(ROUNDS)]
    out = Table(
        title=f"closed loop, warehouse, 360 beams at 10 Hz, {PARTICLES} particles, "
        f"{SIMULATED_S:g} s simulated, median of {ROUNDS} rounds"
    )
    for col in ("loop", "real-time factor", "vs today's loop", "APE rmse (m)", "APE - today's"):
        out.add_column(col, justify="left" if col == "loop" else "right")
    base_ape = rounds[0][0][1]
    verdicts = []
    for i, (name, backend, today) in enumerate(loops):
        rtf = statistics.median(r[i][0] for r in rounds)
        ratio = statistics.median(r[i][0] / r[0][0] for r in rounds)
        ape = rounds[0][i][1]
        out.add_row(name, f"{rtf:.1f}x", f"{ratio:.2f}x", f"{ape:.4f}", f"{ape - base_ape:+.4f}")
        if not today and backend in AIMS:
            verdict = "meets" if ratio >= AIMS[backend] else "misses"
            verdicts.append(f"{backend} lidar {ratio:.2f}x {verdict} the {AIMS[backend]:g}x aim")
    console = Console(width=130)
    console.print(out)
    console.print("; ".join(verdicts) + f" ({load_note()})")


if __name__ == "__main__":
    main()
