"""The alignability study on the new loop, with the introspection monitor scored.

Trains scan-to-scan CorAl's classifier on consecutive scans simulated along the world's
route (the baseline monitor), then runs the alignability study (avoidance and recoveries
on, as by default) with the introspection monitor logging every check and the baseline
scoring every step; writes the study's files, ``monitor.csv`` (ROC-AUC per component,
combined leave-one-seed-out, scan-to-scan) and ``monitor-combiner.json``. Run from the
repository root (about an hour on a loaded 2-core machine)::

    .venv/bin/python scripts/monitor_study.py --out results/monitor_study
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.progress import Progress

from testbed.experiments.alignability_study import StudyConfig, run_study, write_study
from testbed.experiments.coral_eval import train_monitor_classifier
from testbed.localisation.introspection import MonitorConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--laps", type=int, default=4)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--out", type=Path, default=Path("results/monitor_study"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    base = StudyConfig(laps=args.laps, seeds=tuple(args.seeds))
    classifier = train_monitor_classifier(
        [base.world],
        base.lidar,
        base.control.max_speed_mps * base.dt_s,
        args.out / "classifier-coral-consecutive.json",
        0,
    )
    config = StudyConfig(
        laps=args.laps,
        seeds=tuple(args.seeds),
        coral_classifier=str(classifier),
        monitor=MonitorConfig(enabled=True),
    )
    with Progress() as bar:
        task = bar.add_task("runs", total=len(args.seeds))
        study = run_study(config, lambda i, t, limit: bar.update(task, completed=i))
    write_study(study, args.out)
    for r in study.runs:
        s = r.result.summary()
        print(r.seed, s.outcome, f"{s.distance_m:.0f} m", f"max {s.ape_max_m:.2f} m")


if __name__ == "__main__":
    main()
