"""Score the introspection monitor on saved runs, against scan-to-scan CorAl.

Reads the ``<policy>-<seed>.npz`` series that ``scripts/mitigation_policies.py`` saves
(:func:`testbed.studies.mitigation.save_series`), trains scan-to-scan CorAl's
classifier on consecutive scans simulated along the world's route, scores it on the
monitor's checks, and writes ``monitor.csv`` (ROC-AUC per component and moving average,
the leave-one-seed-out combination, scan-to-scan; flag rates on error < 0.1 m) and
``monitor-combiner.json``. Run from the repository root::

    .venv/bin/python scripts/monitor_scores.py results/mitigation/none-*.npz --out results/monitor
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from quality.coral.classifier import load_classifier
from testbed.experiments.spec import ExperimentConfig, study_lidar
from testbed.studies.coral import train_monitor_classifier
from testbed.studies.monitor import (
    scan_to_scan_p,
    score_monitor,
    write_monitor_scores,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path, nargs="+", help="<policy>-<seed>.npz files")
    parser.add_argument("--out", type=Path, default=Path("results/monitor"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    base = ExperimentConfig(lidar=study_lidar())
    classifier = load_classifier(
        train_monitor_classifier(
            [base.world],
            base.lidar,
            base.control.max_speed_mps * base.dt_s,
            args.out / "classifier-coral-consecutive.json",
            0,
        )
    )
    series = []
    for path in args.runs:
        data = np.load(path)
        seed = int(re.findall(r"-(\d+)\.npz$", path.name)[0])
        checked = np.all(np.isfinite(data["monitor"]), axis=1)
        p = scan_to_scan_p(checked, data["pose_est"], data["ranges_m"], base.lidar, classifier)
        series.append((seed, data["monitor"], data["error_m"], p))
    scores, combiner = score_monitor(series)
    write_monitor_scores(scores, combiner, args.out)
    for s in scores:
        print(
            f"{s.component:24s} error > {s.error_m:.1f} m  AUC {s.auroc:.3f}  "
            f"flag rate (error < 0.1 m) {s.flag_rate_good:.3f}  steps {s.steps}"
        )


if __name__ == "__main__":
    main()
