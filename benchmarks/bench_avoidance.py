"""Closed-loop real-time factor with local avoidance, and with the introspection monitor on.

The robot drives the shipped warehouse's default route with the study's 6 m lidar on its
MCL estimate for a fixed stretch of simulated time, in three loops, in turns within one
process: the loop as it was (pure pursuit alone, no monitor), the loop with local
avoidance from the live scan (:mod:`testbed.control.local_controller`), and avoidance
plus the introspection monitor (:mod:`testbed.localisation.introspection`, scan-to-map
CorAl every ``monitor.period_steps`` steps). The clock is the drive's CPU time, from the
first loop step to the last (the monitor's one-off training on the map comes before the
first step and is not timed); each loop's figure is the median over rounds. Run with
``make bench``; the aim is at least half the plain loop's real-time factor.
"""

import dataclasses
import statistics

from rich.console import Console
from rich.table import Table
from timing import cpu_clock, load_note

from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig, study_lidar

SIMULATED_S = 60.0
ROUNDS = 5
TARGET_RATIO = 0.5
# (label, avoidance, monitor)
LOOPS = (
    ("pure pursuit, no monitor (the loop before)", False, False),
    ("local avoidance", True, False),
    ("local avoidance + monitor", True, True),
)


def real_time_factor(simulated_s, avoidance, monitor):
    """Simulated seconds per CPU second of the drive, and the run's summary."""
    base = ExperimentConfig(lidar=study_lidar())
    config = dataclasses.replace(
        base,
        control=dataclasses.replace(base.control, max_time_s=simulated_s),
        avoidance=dataclasses.replace(base.avoidance, enabled=avoidance),
        monitor=dataclasses.replace(base.monitor, enabled=monitor),
    )
    ticks = []
    result = run_experiment(config, on_step=lambda _: ticks.append(cpu_clock()))
    return result.duration_s / (ticks[-1] - ticks[0]), result.summary()


def main():
    real_time_factor(5.0, True, True)  # compile the kernels, warm the caches
    rounds = [[real_time_factor(SIMULATED_S, a, m) for _, a, m in LOOPS] for _ in range(ROUNDS)]
    rtf = [statistics.median(r[i][0] for r in rounds) for i in range(len(LOOPS))]
    ratios = [statistics.median(r[i][0] / r[0][0] for r in rounds) for i in range(len(LOOPS))]
    out = Table(
        title=f"closed loop, warehouse, 6 m lidar, {SIMULATED_S:g} s simulated, CPU time, "
        f"median of {ROUNDS} rounds ({load_note()})"
    )
    for col in ("loop", "real-time factor", "vs plain loop"):
        out.add_column(col, justify="left" if col == "loop" else "right")
    for (label, avoidance, _), factor, ratio, run in zip(
        LOOPS, rtf, ratios, rounds[-1], strict=True
    ):
        note = f" ({run[1].avoided_steps} avoided steps)" if avoidance else ""
        out.add_row(label + note, f"{factor:.1f}x", f"{ratio:.2f}")
    Console().print(out)
    for (label, *_), ratio in zip(LOOPS[1:], ratios[1:], strict=True):
        verdict = "meets" if ratio >= TARGET_RATIO else "misses"
        print(f"{label}: {ratio:.2f} of the plain loop, {verdict} the target of {TARGET_RATIO:.0%}")


if __name__ == "__main__":
    main()
