"""Closed-loop real-time factor: simulator + 360-beam lidar at 10 Hz + MCL with 2000 particles.

The robot drives the shipped warehouse's default route on its MCL estimate for a fixed
stretch of simulated time, with KLD-sampling pinned to 2000 particles. The baseline is
today's loop (before issue 18), swapped into the runner by ``reference_loop.today_loop``:
the PyBullet lidar, the MCL update (``reference_mcl.TodayMCL``), the pure-pursuit
follower and the pose algebra as they were. Against it, in the same run and in turns
(median of 3 rounds): the loop with the PyBullet lidar, with the grid lidar and with the
lookup-table lidar (``lidar.backend``). Each row's APE is printed beside it: with the
PyBullet lidar the filter's numbers are those of today's loop bit for bit; the grid
lidars see a rasterised world, so their scans, and the APE, differ a little. Beside
them, the PyBullet lidar's floor: its rays alone at the drive's poses (``rayTestBatch``
on one thread, in batches, no noise, no filter), timed in the same rounds; today's loop
over that time is the most any loop with the PyBullet lidar could reach.

The acceptance loop is the issue's: pure pursuit on the estimate, no local avoidance
(``avoidance.enabled: false``). The default spec now also runs issue 16's local
avoidance, whose per-step costmap is not part of this issue's work; a second table
times that loop the same way, for information. The real-time factor is simulated
seconds per CPU second of the drive (the loop is single-threaded; on a shared machine
wall time would mostly measure the other jobs). Aims: >= 2x today's with the PyBullet
lidar, >= 4x with the grid lidar, APE within 1 mm of today's. Run with ``make bench``.
"""

import dataclasses
import statistics
import types

from reference_loop import today_loop
from rich.console import Console
from rich.table import Table
from timing import cpu_clock, load_note

import testbed.experiments.runner
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.config import MCLConfig
from testbed.sim.simulator import Simulator
from worlds.catalog import resolve_world

PARTICLES = 2000
SIMULATED_S = 60.0
ROUNDS = 3
AIMS = {"pybullet": 2.0, "grid": 4.0}
APE_TOLERANCE_M = 1e-3
LOOPS = [
    ("today's loop: PyBullet lidar, before issue 18 (baseline)", "pybullet", True),
    ("PyBullet lidar", "pybullet", False),
    ("grid lidar (exact ray casting on the 5 cm grid)", "grid", False),
    ("table lidar (lookup table, 1 degree bins)", "table", False),
]


def drive_config(simulated_s, backend, avoidance):
    """The benchmark drive's spec."""
    config = ExperimentConfig(mcl=MCLConfig(min_particles=PARTICLES, max_particles=PARTICLES))
    return dataclasses.replace(
        config,
        control=dataclasses.replace(config.control, max_time_s=simulated_s),
        lidar=dataclasses.replace(config.lidar, backend=backend),
        avoidance=dataclasses.replace(config.avoidance, enabled=avoidance),
    )


def run(simulated_s, backend, today, avoidance):
    """``(real-time factor, APE rmse, true poses, CPU seconds)`` of one drive."""
    config = drive_config(simulated_s, backend, avoidance)
    runner = testbed.experiments.runner
    clock = runner.time
    # The runner times the drive on this clock: CPU seconds of the (single-threaded) loop.
    runner.time = types.SimpleNamespace(perf_counter=cpu_clock)
    try:
        if today:
            with today_loop():
                result = run_experiment(config)
        else:
            result = run_experiment(config)
    finally:
        runner.time = clock
    assert result.outcome in ("timed_out", "reached"), result.outcome
    rtf = result.duration_s / result.wall_s
    return rtf, result.summary().ape_rmse_m, result.pose_true, result.wall_s


def lidar_floor(poses, avoidance):
    """``(cast, close)``: the PyBullet lidar's rays alone at ``poses`` (one scan each), and
    the simulator's release."""
    config = drive_config(SIMULATED_S, "pybullet", avoidance)
    sim = Simulator(resolve_world(config.world), config.lidar, config.robot, config.odometry)
    sim.reset(poses[0])
    return (lambda: sim.expected_ranges(poses, num_threads=1)), sim.close


def compare(title, avoidance, console):
    """Time the loops in turns; print their table; return ``{backend: (ratio, dAPE)}`` and
    the PyBullet lidar's floor as a ratio to today's loop."""
    for _, backend, today in LOOPS:
        run(3.0, backend, today, avoidance)  # compile the kernels, build the tables, warm up
    cast, close = lidar_floor(run(SIMULATED_S, "pybullet", False, avoidance)[2], avoidance)
    cast()
    rounds = []
    for _ in range(ROUNDS):
        drives = [run(SIMULATED_S, b, t, avoidance) for _, b, t in LOOPS]
        t0 = cpu_clock()
        cast()
        rounds.append((drives, cpu_clock() - t0))
    close()
    out = Table(title=title)
    for col in ("loop", "real-time factor", "vs today's loop", "APE rmse (m)", "APE - today's"):
        out.add_column(col, justify="left" if col == "loop" else "right")
    base_ape = rounds[0][0][0][1]
    found = {}
    for i, (name, backend, today) in enumerate(LOOPS):
        rtf = statistics.median(r[i][0] for r, _ in rounds)
        ratio = statistics.median(r[i][0] / r[0][0] for r, _ in rounds)
        ape = rounds[0][0][i][1]
        out.add_row(name, f"{rtf:.1f}x", f"{ratio:.2f}x", f"{ape:.4f}", f"{ape - base_ape:+.4f}")
        if not today:
            found[backend] = (ratio, ape - base_ape)
    # Today's drive took r[0][3] CPU seconds; the rays of the PyBullet drive's poses take
    # `floor` (the drives follow the same route, so they cast as many scans).
    ceiling = statistics.median(r[0][3] / floor for r, floor in rounds)
    floor_rtf = statistics.median(r[1][0] * r[1][3] / floor for r, floor in rounds)
    out.add_row("PyBullet lidar's rays alone (floor)", f"{floor_rtf:.1f}x", f"{ceiling:.2f}x")
    console.print(out)
    return found, ceiling


def main():
    console = Console(width=130)
    head = f"warehouse, 360 beams at 10 Hz, {PARTICLES} particles, {SIMULATED_S:g} s simulated"
    found, ceiling = compare(
        f"closed loop (the issue's: no local avoidance), {head}, median of {ROUNDS} rounds",
        False,
        console,
    )
    with_avoidance, _ = compare(
        f"for information: the default loop with issue 16's local avoidance, {head}",
        True,
        console,
    )
    for backend, aim in AIMS.items():
        ratio, d_ape = found[backend]
        verdict = "meets" if ratio >= aim and abs(d_ape) <= APE_TOLERANCE_M else "misses"
        console.print(
            f"ACCEPTANCE closed loop, {backend} lidar: {ratio:.2f}x today's loop (target >= "
            f"{aim:g}x), APE {d_ape * 1e3:+.2f} mm (target within 1 mm): {verdict}"
        )
    console.print(
        f"the PyBullet lidar's rays alone cost 1/{ceiling:.2f} of today's loop: no loop with "
        f"that lidar can run faster than {ceiling:.2f}x today's (rayTestBatch's cost per ray)"
    )
    console.print(
        "with local avoidance (information): "
        + ", ".join(f"{b} {r:.2f}x" for b, (r, _) in with_avoidance.items())
        + f" (CPU time, {load_note()})"
    )


if __name__ == "__main__":
    main()
