"""Sweep throughput in the steady state: serial, 2 local workers, Ray with 2 CPUs and a
2-node Ray cluster on this machine (1 CPU per node), in one run, as ratios to serial.

The sweep: every pair of the warehouse (9), shortest and risk-aware paths, 6 seeds, with
an MCL of 5000 particles so that each run drives for a second or more: 108 runs (the
table prints the mean run time it measured). Each backend starts cold (a fresh database,
empty per-process caches, fresh worker processes; the alignability map comes from the
disk cache) and its runs per minute count the whole dispatch, worker start-up included;
serial runs in this process, already warm from the cache measurement. The cluster is
started before the sweep, as a user's would be (``ray start`` on each node, bound to the
loopback interface, token authentication on), and its start-up is not counted. Every
backend must give the same metrics. The per-worker cache's saving is the mean time of a
run with every cache of the process cleared (world, grid, distance field, cost map,
planned path) minus the same run with them warm.

Aims on 2 idle cores: 2 local workers >= 1.8x serial, Ray (2 CPUs) and the 2-node cluster
>= 1.7x. Run with ``make bench``, or alone (``--pairs 2 --seeds 2`` for a quick check):
``PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_sweep.py``.
"""

import argparse
import os
import sqlite3
import statistics
import tempfile
from pathlib import Path

from rich.console import Console
from rich.table import Table
from timing import load_note

from testbed.experiments import cache
from testbed.sweeps.cluster import LoopbackCluster
from testbed.sweeps.db import METRIC_NAMES, WALL_CLOCK_METRICS
from testbed.sweeps.run import run_sweep
from testbed.sweeps.runs import execute, runs_of
from testbed.sweeps.spec import sweep_from_mapping
from worlds.errors import InputError

PAIRS = 9
SEEDS = 6
PARTICLES = 5000
AIMS = {"2 local workers": 1.8, "Ray local, 2 CPUs": 1.7, "Ray cluster, 2 nodes x 1 CPU": 1.7}
CACHE_RUNS = 3


def bench_sweep(pairs, seeds, particles):
    mcl = {"min_particles": particles, "max_particles": particles}
    return sweep_from_mapping(
        {
            "name": "bench",
            "base": {"world": "warehouse", "pairs": list(range(pairs)), "mcl": mcl},
            "grid": {"seeds": [seeds]},
        }
    )


def metrics(path):
    cols = [m for m in METRIC_NAMES if m not in WALL_CLOCK_METRICS]
    with sqlite3.connect(path) as con:
        return con.execute(f"SELECT key, {', '.join(cols)} FROM runs ORDER BY key").fetchall()


def mean_run_s(path):
    with sqlite3.connect(path) as con:
        return statistics.mean(w for (w,) in con.execute("SELECT wall_s FROM runs"))


def cache_saving(sweep):
    """Mean seconds per run with cold and with warm per-process caches."""
    runs = [r for r in runs_of(sweep.points[0].config) if r.planner == "risk_aware"][:CACHE_RUNS]
    cold, warm = [], []
    for run in runs:
        cache.clear()
        cold.append(execute(run).wall_s)
        warm.append(execute(run).wall_s)
    return sum(cold) / len(cold), sum(warm) / len(warm)


def measure(label, sweep, db, **backend):
    """(label, runs/min, mean run s, metrics) of one backend from cold; ``None`` numbers
    where Ray is not installed."""
    cache.clear()
    try:
        outcome = run_sweep(sweep, db, **backend)
    except InputError:  # the ray extra is not installed
        return label, None, None, None
    assert outcome.done == outcome.total and outcome.failed == 0, (label, outcome)
    return label, outcome.done / outcome.wall_s * 60.0, mean_run_s(db), metrics(db)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=PAIRS, help="warehouse pairs 0..N-1")
    parser.add_argument("--seeds", type=int, default=SEEDS)
    parser.add_argument("--particles", type=int, default=PARTICLES)
    args = parser.parse_args()
    sweep = bench_sweep(args.pairs, args.seeds, args.particles)
    load_before = load_note()
    with tempfile.TemporaryDirectory() as tmp:
        cluster = LoopbackCluster(2, 1, Path(tmp) / "cluster-logs")
        os.environ.update(cluster.env)  # before Ray is first imported: it reads them then
        cold_s, warm_s = cache_saving(sweep)  # also compiles the kernels, fills the disk cache
        rows = [
            measure("serial", sweep, Path(tmp) / "serial.db", workers=1),
            measure("2 local workers", sweep, Path(tmp) / "local.db", workers=2),
            measure("Ray local, 2 CPUs", sweep, Path(tmp) / "ray.db", workers=2, backend="ray"),
        ]
        if rows[-1][1] is not None:
            with cluster:
                rows.append(
                    measure(
                        "Ray cluster, 2 nodes x 1 CPU",
                        sweep,
                        Path(tmp) / "cluster.db",
                        backend="ray",
                        address=cluster.address,
                    )
                )
    report(rows, sweep, args, load_before, cold_s, warm_s)


def report(rows, sweep, args, load_before, cold_s, warm_s):
    reference, serial_rate = rows[0][3], rows[0][1]
    for label, _, _, values in rows[1:]:
        assert values is None or values == reference, f"{label} gave other numbers"
    console = Console(width=120)
    out = Table(
        title=f"sweep: warehouse, {args.pairs} pairs x 2 planners x {args.seeds} seeds, "
        f"MCL {args.particles} particles: {len(reference)} runs, {os.cpu_count()} cores"
    )
    for col in ("backend", "runs/min", "mean run (s)", "vs serial", "aim", "same numbers"):
        out.add_column(col, justify="left" if col == "backend" else "right")
    verdicts = []
    for label, rate, run_s, values in rows:
        if rate is None:
            out.add_row(label, "ray not installed", "-", "-", "-", "-")
            continue
        ratio = rate / serial_rate
        aim = AIMS.get(label)
        if aim is not None:
            verdicts.append(f"{label} {ratio:.2f}x ({'meets' if ratio >= aim else 'misses'})")
        out.add_row(
            label,
            f"{rate:.1f}",
            f"{run_s:.2f}",
            f"{ratio:.2f}x",
            "-" if aim is None else f">= {aim:g}x",
            str(values == reference),
        )
    console.print(out)
    console.print(
        f"{'; '.join(verdicts)}; {load_before} before, {load_note()} after "
        "(the aims hold on 2 idle cores)"
    )
    saving = cold_s - warm_s
    console.print(
        f"per-worker caches: a run takes {cold_s:.2f} s cold, {warm_s:.2f} s warm: "
        f"{saving:.2f} s ({saving / cold_s:.0%}) saved per run "
        f"(mean of {CACHE_RUNS} risk-aware runs; world, grid, cost map and path cached)"
    )


if __name__ == "__main__":
    main()
