"""Timing shared by the benchmarks (each runs as a script, so this folder is on the path)."""

import time


def best_seconds(fn, repeats=3):
    """Best wall time of ``repeats`` calls of ``fn`` (the least disturbed by other load)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)
