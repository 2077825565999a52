"""Closed-loop real-time factor among people: 0, 20 and 100 people, both lidar backends.

The robot drives the shipped warehouse's default route on its MCL estimate (the default
loop: local avoidance on) for a fixed stretch of simulated time while the crowd study's
people walk the aisles and cross aisles (:data:`testbed.studies.crowd.WAREHOUSE_WAYS`).
Each row is the median over rounds of its real-time factor (simulated seconds per CPU
second of the drive) and of its ratio to the same backend's loop without actors, timed in
turns in the same process. Aim (issue 30): 20 people cost at most 20 % of the grid-lidar
loop, i.e. a ratio of at least 1 / 1.2. Run with ``make bench`` or on its own.
"""

import dataclasses
import statistics
import types

from rich.console import Console
from rich.table import Table
from timing import cpu_clock, load_note

import testbed.experiments.runner
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.sim.actor_config import ActorsSpec
from testbed.studies.crowd import WAREHOUSE_WAYS

SIMULATED_S = 30.0
ROUNDS = 3
PEOPLE = (0, 20, 100)
BACKENDS = ("grid", "pybullet")
AIM_RATIO = 1.0 / 1.2  # 20 people at most 20 % dearer than none, grid lidar


def run(backend, people, simulated_s=SIMULATED_S):
    """Real-time factor of one drive, on the CPU clock."""
    config = ExperimentConfig(actors=ActorsSpec(people=people, paths=WAREHOUSE_WAYS))
    config = dataclasses.replace(
        config,
        control=dataclasses.replace(config.control, max_time_s=simulated_s),
        lidar=dataclasses.replace(config.lidar, backend=backend),
        recovery=dataclasses.replace(config.recovery, continue_after_contact=True),
    )
    runner = testbed.experiments.runner
    clock = runner.time
    runner.time = types.SimpleNamespace(perf_counter=cpu_clock)
    try:
        result = run_experiment(config)
    finally:
        runner.time = clock
    return result.duration_s / result.wall_s


def main():
    console = Console(width=120)
    for backend in BACKENDS:
        for people in PEOPLE:
            run(backend, people, 2.0)  # compile, build the grids, warm up
    rounds = [{(b, n): run(b, n) for b in BACKENDS for n in PEOPLE} for _ in range(ROUNDS)]
    out = Table(
        title=f"closed loop among people, warehouse, {SIMULATED_S:g} s simulated, "
        f"median of {ROUNDS} rounds ({load_note()})"
    )
    for col in ("lidar", "people", "real-time factor", "vs no actors"):
        out.add_column(col, justify="right")
    ratios = {}
    for backend in BACKENDS:
        for people in PEOPLE:
            rtf = statistics.median(r[(backend, people)] for r in rounds)
            ratio = statistics.median(r[(backend, people)] / r[(backend, 0)] for r in rounds)
            ratios[(backend, people)] = ratio
            out.add_row(backend, str(people), f"{rtf:.1f}x", f"{ratio:.2f}x")
    console.print(out)
    ratio = ratios[("grid", 20)]
    verdict = "meets" if ratio >= AIM_RATIO else "misses"
    console.print(
        f"ACCEPTANCE 20 people, grid lidar: {ratio:.2f}x the loop without actors "
        f"(target >= {AIM_RATIO:.2f}x, i.e. at most 20 % dearer): {verdict}"
    )


if __name__ == "__main__":
    main()
