"""Do mitigation policies lower the error? Every policy on the same lapped runs, paired.

Drives the warehouse tour with the 6 m study lidar once per seed and policy, with the
introspection monitor on, and writes ``policies.csv`` and ``policy_summary.csv``
(:mod:`testbed.studies.mitigation`). Run from the repository root::

    .venv/bin/python scripts/mitigation_policies.py --laps 1 --out results/mitigation

``--merge DIR...`` instead reads the ``policies.csv`` of earlier runs (e.g. one process
per policy) and writes the combined files to ``--out``. ``policy_stretch.csv`` counts
the lost episodes of each pair on the stretch both runs drove
(:func:`~testbed.studies.mitigation.stretch_table`).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np
from rich.progress import Progress

from testbed.control.mitigation import POLICIES
from testbed.experiments.metrics import travelled
from testbed.experiments.spec import load_spec
from testbed.studies.alignability import StudyConfig
from testbed.studies.mitigation import (
    policy_table,
    read_policies,
    run_policies,
    stretch_table,
    write_policies,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, help="a study spec (YAML)")
    parser.add_argument("--laps", type=int, default=1)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    parser.add_argument("--out", type=Path, default=Path("results/mitigation"))
    parser.add_argument("--merge", type=Path, nargs="+", help="folders with policies.csv")
    args = parser.parse_args()
    overrides = {"laps": args.laps, "seeds": tuple(args.seeds)}
    config = (
        load_spec(StudyConfig, args.config, overrides) if args.config else StudyConfig(**overrides)
    )
    if args.merge:
        rows = read_policies([folder / "policies.csv" for folder in args.merge])
    else:
        with Progress() as bar:
            task = bar.add_task("runs", total=len(args.policies) * len(args.seeds))
            rows = run_policies(
                config,
                args.policies,
                lambda policy, seed: bar.update(
                    task, advance=1, description=f"{policy} seed {seed}"
                ),
                save_dir=args.out,
            )
    write_policies(config, rows, args.out)
    for row in policy_table(rows):
        print(row)
    series = {}
    for folder in args.merge or [args.out]:
        for path in sorted(Path(folder).glob("*-*.npz")):
            policy, seed = path.stem.rsplit("-", 1)
            data = np.load(path)
            series[(policy, int(seed))] = (data["error_m"], travelled(data["pose_true"]))
    stretch = stretch_table(series)
    if stretch:
        with (args.out / "policy_stretch.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(stretch[0]))
            writer.writeheader()
            writer.writerows(stretch)
        for row in stretch:
            print(row)


if __name__ == "__main__":
    main()
