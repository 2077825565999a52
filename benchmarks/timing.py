"""Timing shared by the benchmarks (each runs as a script, so this folder is on the path)."""

import os
import statistics
import time

# The clock of single-threaded work on a shared machine: CPU seconds of this process (all
# its threads), which other jobs' load does not inflate as it inflates wall time (on the
# 2-core machine at a load average of 40, wall time ran 30x the CPU time). Work that runs
# in other processes (async vector envs) needs the wall clock.
cpu_clock = time.process_time


def best_seconds(fn, repeats=3, clock=time.perf_counter):
    """Best time of ``repeats`` calls of ``fn`` (the least disturbed by other load), on
    ``clock`` (wall time by default, :data:`cpu_clock` for CPU time)."""
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return min(times)


def rounds_of(fns, rounds=3, repeats=3, clock=time.perf_counter):
    """Best seconds of each of ``fns`` per round, measured in turns: ``(rounds, len(fns))``.

    On a shared machine the load drifts within seconds: timing the candidates side by
    side, round after round, and taking medians of per-round ratios (:func:`median_ratio`)
    keeps a drift from favouring any of them.
    """
    return [[best_seconds(fn, repeats, clock) for fn in fns] for _ in range(rounds)]


def median_ratio(times, numerator, denominator):
    """Median over the rounds of ``times[r][numerator] / times[r][denominator]``."""
    return statistics.median(row[numerator] / row[denominator] for row in times)


def median_seconds(times, index):
    """Median over the rounds of one candidate's best seconds."""
    return statistics.median(row[index] for row in times)


def load_note():
    """The 1-minute load average and the core count, to print beside the timings."""
    return f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"


def cpu_threads():
    """How many of this process's threads may run at once (its CPU affinity)."""
    return len(os.sched_getaffinity(0))
