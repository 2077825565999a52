"""How much of each mapping defect a map-only method could see, and the AP that allows.

For each CARMEN log, builds the benchmark's two mapping defects (``--seed``, default 0,
the seed ``map-quality-bench`` uses) and reports per defect and context radius the
observable share of the defect mask and the expected AP of the oracle of
:mod:`quality.maps.observability` (observable defect cells first, the rest in random
order, or by stratum), and with ``--detector`` the detector's AP next to it. Writes
``observability.csv``. Run::

    L=../shared/data/laser
    python scripts/map_defect_observability.py $L/aces-corrected.log.gz \\
        $L/fhw-corrected.log.gz $L/belgioioso-corrected.log.gz \\
        $L/freiburg-079-corrected.log.gz --context 0 --context 10 --context 40 \\
        --detector results/map-quality-logs/detector.pt --out results/map-defect-observability
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from testbed.studies.log_maps import MapBuildRun, defect_observability
from testbed.studies.map_quality import write_csv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="+", help="CARMEN corrected logs")
    parser.add_argument("--seed", type=int, default=0, help="defect seed (benchmark: 0)")
    parser.add_argument(
        "--context", type=float, action="append", help="context radius r in cells (repeat)"
    )
    parser.add_argument("--detector", type=Path, help="a trained detector.pt to place")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    score = None
    if args.detector is not None:
        from quality.maps.detector import load_detector

        score = load_detector(args.detector).score_map
    rows = []
    for log in args.logs:  # a loop over the few logs
        for row in defect_observability(
            log, MapBuildRun(seed=args.seed), args.context or [0.0], score
        ):
            rows.append({**dataclasses.asdict(row), "observable_share": row.observable_share})
            print(
                f"{row.log:28s} {row.defect:13s} r={row.context_cells:4.0f} "
                f"mask {row.mask_cells / row.domain_cells:.3f} of domain, "
                f"observable {row.observable_share:.3f}, oracle AP {row.oracle_ap:.3f} "
                f"(strata {row.oracle_ap_strata:.3f}, kinds alone {row.kinds_ap:.3f}), "
                f"score AP {row.score_ap:.3f} "
                f"(observable only {row.score_ap_observable:.3f})",
                flush=True,
            )
    args.out.mkdir(parents=True, exist_ok=True)
    print(write_csv(args.out / "observability.csv", rows))


if __name__ == "__main__":
    main()
