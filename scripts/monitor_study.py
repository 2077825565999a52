"""The alignability study on the new loop, with the introspection monitor scored.

Trains scan-to-scan CorAl's classifier on consecutive scans simulated along the world's
route (the baseline monitor), then drives the alignability study's runs (avoidance and
recoveries on, as by default) with the introspection monitor logging every check and the
baseline scoring the same steps. ``--seed K`` drives one run and saves it
(``run-K.pkl``), so runs can go in parallel processes; ``--assemble`` puts the saved runs
together and writes the study's files, ``monitor.csv`` (ROC-AUC per component, combined
leave-one-seed-out, scan-to-scan) and ``monitor-combiner.json``. ``--from-runs DIR``
instead takes runs the mitigation study drove and saved (``<policy>-<seed>.pkl`` and
``.npz``, ``scripts/mitigation_policies.py``; ``--policy`` picks which) and writes the
study of those. Run from the repository root::

    for k in 0 1 2 3 4; do .venv/bin/python scripts/monitor_study.py --seed $k & done; wait
    .venv/bin/python scripts/monitor_study.py --assemble
    .venv/bin/python scripts/monitor_study.py --from-runs results/mitigation --out results/study
"""

from __future__ import annotations

import argparse
import pickle
from pathlib import Path

import numpy as np

from quality.coral.classifier import load_classifier
from testbed.localisation.introspection import MonitorConfig
from testbed.studies.alignability import (
    StudyConfig,
    assemble_study,
    study_run,
    write_study,
)
from testbed.studies.coral import train_monitor_classifier


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--laps", type=int, default=4)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--seed", type=int, help="drive this seed's run only and save it")
    parser.add_argument("--assemble", action="store_true", help="write the study of the runs")
    parser.add_argument("--from-runs", type=Path, help="a mitigation study's saved runs")
    parser.add_argument("--policy", default="none", help="whose runs --from-runs reads")
    parser.add_argument("--out", type=Path, default=Path("results/monitor_study"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    config = StudyConfig(
        laps=args.laps, seeds=tuple(args.seeds), monitor=MonitorConfig(enabled=True)
    )
    if args.from_runs:
        classifier = load_classifier(_train_scan_to_scan(config, args.out, 0))
        runs = []
        for k in args.seeds:
            stem = args.from_runs / f"{args.policy}-{k}"
            result = pickle.loads(stem.with_suffix(".pkl").read_bytes())
            ranges = np.load(stem.with_suffix(".npz"))["ranges_m"].astype(float)
            runs.append(study_run(config, k, scan_to_scan=classifier, driven=(result, ranges)))
        write_study(assemble_study(config, runs), args.out)
        return
    if args.assemble:
        runs = [pickle.loads((args.out / f"run-{k}.pkl").read_bytes()) for k in args.seeds]
        write_study(assemble_study(config, runs), args.out)
        for r in runs:
            s = r.result.summary()
            print(r.seed, s.outcome, f"{s.distance_m:.0f} m", f"max {s.ape_max_m:.2f} m")
        return
    path = _train_scan_to_scan(config, args.out, args.seed)
    run = study_run(config, args.seed, scan_to_scan=load_classifier(path))
    (args.out / f"run-{args.seed}.pkl").write_bytes(pickle.dumps(run))


def _train_scan_to_scan(config: StudyConfig, out: Path, seed: int) -> Path:
    """Scan-to-scan CorAl's classifier (the baseline monitor), trained on the route."""
    path = out / f"classifier-coral-consecutive-{seed}.json"
    return train_monitor_classifier(
        [config.world], config.lidar, config.control.max_speed_mps * config.dt_s, path, 0
    )


if __name__ == "__main__":
    main()
