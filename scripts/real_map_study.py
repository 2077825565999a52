"""The real-map study: risk-aware against shortest paths, and alignability against error, on
the shared ROS maps (``../shared/data/maps``) with the study's 6 m lidar.

Per map: ``testbed compare`` with sampled pairs (``random:N``, ``places.seed`` 0) and
``testbed alignability-vs-error`` on the map's automatic tour, both through the library
(:func:`~testbed.studies.compare.run_comparison`,
:func:`~testbed.studies.alignability.run_study`), with the default robot
(planning radius 0.45 m; a 0.1 m margin made pure pursuit clip door frames). Freiburg 79's
doors are narrower than that 0.9 m disc, so its robot region is one room: its pairs keep
only :data:`SEPARATION_M` apart. Writes one results folder per map and job under
``--out`` and ``--out/table.md``, the README's table.

    python scripts/real_map_study.py --out results/real_maps
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from testbed.studies.alignability import StudyConfig, run_study, write_study
from testbed.studies.compare import CompareConfig, run_comparison, save_comparison
from worlds.config import from_mapping

MAPS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "maps"
REAL_MAPS = {
    "DIAG_floor1": MAPS / "patrolling_sim/DIAG_floor1/DIAG_floor1.yaml",
    "DIAG_labs": MAPS / "patrolling_sim/DIAG_labs/DIAG_labs.yaml",
    "Freiburg79": MAPS / "ipa_coverage_planning/Freiburg79_scan.png",
    "Freiburg101": MAPS / "ipa_coverage_planning/Freiburg101_scan.png",
    "intel": MAPS / "ipa_coverage_planning/intel_map.png",
}
# Pair separation where the robot's region is too small for --separation (m).
SEPARATION_M = {"Freiburg79": 3.0}
COLUMNS = (
    "map",
    "pairs",
    "runs",
    "APE rmse shortest (m)",
    "APE rmse risk-aware (m)",
    "pairs won",
    "Wilcoxon p",
    "length overhead",
    "reached s / r",
    "alpha vs error: Spearman rho, AUROC",
)


def compare_row(name: str, world: Path, args: argparse.Namespace) -> list[str]:
    config = from_mapping(
        CompareConfig,
        {
            "world": str(world),
            "pairs": f"random:{args.pairs}",
            "seeds": args.seeds,
            "places": {"min_separation_m": SEPARATION_M.get(name, args.separation)},
        },
    )
    comparison = run_comparison(config)
    save_comparison(comparison, args.out / name / "compare")
    rows = comparison.rows()
    stats = comparison.stats()
    by = {k: [r for r in rows if r.planner == k] for k in ("shortest", "risk_aware")}
    test = stats.paired_tests_shortest_minus_risk_aware["ape_rmse_m"]
    overhead = np.mean([p.length_overhead for p in stats.pairs.values()])
    reached = " / ".join(f"{np.mean([r.success for r in by[k]]):.0%}" for k in by)
    return [
        str(stats.n_pairs),
        str(len(rows)),
        f"{np.mean([r.ape_rmse_m for r in by['shortest']]):.3f}",
        f"{np.mean([r.ape_rmse_m for r in by['risk_aware']]):.3f}",
        f"{stats.risk_aware_lower_error_pairs} / {stats.n_pairs}",
        "-" if test.wilcoxon_p is None else f"{test.wilcoxon_p:.3g}",
        f"{overhead:+.0%}",
        reached,
    ]


def study_cell(name: str, world: Path, args: argparse.Namespace) -> str:
    config = from_mapping(
        StudyConfig,
        {"world": str(world), "laps": args.laps, "seeds": list(range(args.runs))},
    )
    study = run_study(config)
    write_study(study, args.out / name / "alignability-vs-error")
    scores = [r.correlation["alpha_nobili"] for r in study.runs]
    rho = np.mean([s.spearman_rho for s in scores])
    aurocs = [s.auroc for s in scores if np.isfinite(s.auroc)]
    # No AUROC without a failure (an error above failure_m) in a run.
    return f"{rho:+.2f}, " + (f"{np.mean(aurocs):.2f}" if aurocs else "-")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/real_maps"))
    parser.add_argument("--maps", nargs="*", default=list(REAL_MAPS), choices=list(REAL_MAPS))
    parser.add_argument("--pairs", type=int, default=3, help="sampled pairs per map")
    parser.add_argument("--seeds", type=int, default=2, help="runs per pair and planner")
    parser.add_argument("--separation", type=float, default=10.0, help="pair ends apart (m)")
    parser.add_argument("--laps", type=int, default=1, help="alignability-vs-error laps")
    parser.add_argument("--runs", type=int, default=2, help="alignability-vs-error runs")
    args = parser.parse_args()
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.maps:
        world = REAL_MAPS[name]
        cells = [name, *compare_row(name, world, args), study_cell(name, world, args)]
        lines.append("| " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
        # Written after every map, so a long study can be read while it runs.
        (args.out / "table.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
