"""Timing shared by the benchmarks (each runs as a script, so this folder is on the path)."""

import os
import statistics
import time


def best_seconds(fn, repeats=3):
    """Best wall time of ``repeats`` calls of ``fn`` (the least disturbed by other load)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def rounds_of(fns, rounds=3, repeats=3):
    """Best seconds of each of ``fns`` per round, measured in turns: ``(rounds, len(fns))``.

    On a shared machine the load drifts within seconds: timing the candidates side by
    side, round after round, and taking medians of per-round ratios (:func:`median_ratio`)
    keeps a drift from favouring any of them.
    """
    return [[best_seconds(fn, repeats) for fn in fns] for _ in range(rounds)]


def median_ratio(times, numerator, denominator):
    """Median over the rounds of ``times[r][numerator] / times[r][denominator]``."""
    return statistics.median(row[numerator] / row[denominator] for row in times)


def median_seconds(times, index):
    """Median over the rounds of one candidate's best seconds."""
    return statistics.median(row[index] for row in times)


def load_note():
    """The 1-minute load average and the core count, to print beside the timings."""
    return f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
