"""Sweep throughput on the demo's runs: serial, 2 local workers and Ray local, in one run.

The runs are the demo's (``testbed compare --world warehouse --seeds 3``: shortest and
risk-aware paths, 3 seeds) on its first three pairs: 18 runs, each backend starting cold
(a fresh database, empty per-process caches, fresh worker processes; the alignability
map comes from the disk cache). Runs per minute count the whole dispatch, worker start-up
included. The per-worker cache's saving is the mean time of a run with every cache of the
process cleared (world, grid, distance field, cost map, planned path) minus the same run
with them warm. Every backend must give the same metrics. Run with ``make bench``; the aim
is >= 1.8x for 2 workers over serial (on 2 free cores).
"""

import os
import sqlite3
import tempfile
from pathlib import Path

from rich.console import Console
from rich.table import Table
from timing import load_note

from testbed.experiments import cache
from testbed.sweeps.db import METRIC_NAMES, WALL_CLOCK_METRICS
from testbed.sweeps.run import run_sweep
from testbed.sweeps.runs import execute, runs_of
from testbed.sweeps.spec import sweep_from_mapping
from worlds.errors import InputError

PAIRS = [0, 1, 2]
SEEDS = 3
TARGET_SPEEDUP = 1.8
CACHE_RUNS = 3


def demo_sweep():
    return sweep_from_mapping(
        {
            "name": "bench",
            "base": {"world": "warehouse", "pairs": PAIRS},
            "grid": {"seeds": [SEEDS]},
        }
    )


def metrics(path):
    cols = [m for m in METRIC_NAMES if m not in WALL_CLOCK_METRICS]
    with sqlite3.connect(path) as con:
        return con.execute(f"SELECT key, {', '.join(cols)} FROM runs ORDER BY key").fetchall()


def cache_saving(sweep):
    """Mean seconds per run with cold and with warm per-process caches."""
    runs = [r for r in runs_of(sweep.points[0].config) if r.planner == "risk_aware"][:CACHE_RUNS]
    cold, warm = [], []
    for run in runs:
        cache.clear()
        cold.append(execute(run).wall_s)
        warm.append(execute(run).wall_s)
    return sum(cold) / len(cold), sum(warm) / len(warm)


def main():
    sweep = demo_sweep()
    cold_s, warm_s = cache_saving(sweep)  # also compiles the kernels and fills the disk cache
    backends = [
        ("serial", "local", 1),
        ("2 local workers", "local", 2),
        ("Ray local, 2 CPUs", "ray", 2),
    ]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, backend, workers in backends:
            cache.clear()
            db = Path(tmp) / f"{backend}-{workers}.db"
            try:
                outcome = run_sweep(sweep, db, workers=workers, backend=backend)
            except InputError:  # the ray extra is not installed
                rows.append((label, None, None))
                continue
            assert outcome.done == outcome.total and outcome.failed == 0, outcome
            rows.append((label, outcome.done / outcome.wall_s * 60.0, metrics(db)))
    reference = rows[0][2]
    for label, _, values in rows[1:]:
        assert values is None or values == reference, f"{label} gave other numbers"
    serial_rate = rows[0][1]
    console = Console(width=120)
    out = Table(
        title=f"sweep of the demo's runs (warehouse, pairs {PAIRS}, {SEEDS} seeds: "
        f"{len(reference)} runs), {os.cpu_count()} cores"
    )
    for col in ("backend", "runs/min", "vs serial", "same numbers"):
        out.add_column(col, justify="left" if col == "backend" else "right")
    for label, rate, values in rows:
        if rate is None:
            out.add_row(label, "ray not installed", "-", "-")
            continue
        out.add_row(label, f"{rate:.1f}", f"{rate / serial_rate:.2f}x", str(values == reference))
    console.print(out)
    speedup = rows[1][1] / serial_rate
    verdict = "meets" if speedup >= TARGET_SPEEDUP else "misses"
    console.print(
        f"2 local workers: {speedup:.2f}x serial, {verdict} the {TARGET_SPEEDUP:g}x aim "
        f"({len(reference)} short runs: each spawned worker's imports and cold caches count; "
        f"{load_note()})"
    )
    saving = cold_s - warm_s
    console.print(
        f"per-worker caches: a run takes {cold_s:.2f} s cold, {warm_s:.2f} s warm: "
        f"{saving:.2f} s ({saving / cold_s:.0%}) saved per run "
        f"(mean of {CACHE_RUNS} risk-aware runs; world, grid, cost map and path cached)"
    )


if __name__ == "__main__":
    main()
