"""Closed-loop real-time factor with local avoidance and the introspection monitor on.

The robot drives the shipped warehouse's default route with the study's 6 m lidar on its
MCL estimate for a fixed stretch of simulated time, twice in one process: the loop as it
was (pure pursuit alone, no monitor) and the loop with local avoidance from the live scan
(:mod:`testbed.control.local_controller`) and the introspection monitor
(:mod:`testbed.localisation.introspection`, scan-to-map CorAl every
``monitor.period_steps`` steps). The monitor's one-off training on the map happens before
the drive and is not timed. Run with ``make bench``; the aim is at least half the plain
loop's real-time factor.
"""

import dataclasses

from rich.console import Console
from rich.table import Table

from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig, study_lidar

SIMULATED_S = 60.0
TARGET_RATIO = 0.5


def run(simulated_s, avoid_and_monitor):
    base = ExperimentConfig(lidar=study_lidar())
    config = dataclasses.replace(
        base,
        control=dataclasses.replace(base.control, max_time_s=simulated_s),
        avoidance=dataclasses.replace(base.avoidance, enabled=avoid_and_monitor),
        monitor=dataclasses.replace(base.monitor, enabled=avoid_and_monitor),
    )
    result = run_experiment(config)
    return result.duration_s / result.wall_s, result.summary()


def main():
    run(5.0, True)  # compile the kernels, warm the caches
    plain_rtf, _ = run(SIMULATED_S, False)
    full_rtf, summary = run(SIMULATED_S, True)
    out = Table(title=f"closed loop, warehouse, 6 m lidar, {SIMULATED_S:g} s simulated")
    for col in ("loop", "real-time factor", "vs plain loop"):
        out.add_column(col, justify="left" if col == "loop" else "right")
    out.add_row("pure pursuit, no monitor (the loop before)", f"{plain_rtf:.1f}x", "1.00")
    out.add_row(
        f"local avoidance + monitor ({summary.avoided_steps} avoided steps)",
        f"{full_rtf:.1f}x",
        f"{full_rtf / plain_rtf:.2f}",
    )
    Console().print(out)
    ratio = full_rtf / plain_rtf
    verdict = "meets" if ratio >= TARGET_RATIO else "misses"
    print(f"{verdict} the target of {TARGET_RATIO:.0%} of the plain loop (machine load skews it)")


if __name__ == "__main__":
    main()
