"""Map-quality VAE on every real map: its figure, and the transfer table.

For each real map in ``../shared/data/maps``: train the VAE on it (calibrating tau_L on
it), write the three-panel figure with ``loss.npy`` / ``flags.npy`` / ``flags.png``
(what ``testbed map-quality MAP --train`` writes), then inject defects into it and into
every other real map and the shipped worlds (obstacle interiors unknown, as a laser
map shows them) and score the VAE and the baselines (what
``testbed map-quality-bench`` writes). Finally ``transfer.csv`` holds the mean held-out
scores per training map, defect and method, and ``transfer.png`` the VAE's mean held-out
AUROC. Run::

    .venv/bin/python scripts/map_quality_figures.py --out results/map-quality-transfer
"""

from __future__ import annotations

import argparse
from pathlib import Path

from quality.maps.vae import train_vae
from quality.maps.vae_net import VAEConfig
from testbed.figures.map_quality import plot_transfer, save_assessment
from testbed.studies.map_quality import transfer_rows, write_bench, write_csv
from worlds.catalog import resolve_grid
from worlds.grid import OccupancyGrid

MAPS_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "maps"
# The IPA images have no YAML: 0.05 m per cell is the data README's value, and resolve_grid
# reads Intel with the README's thresholds (its greys are not map_server levels).
REAL_MAPS = (
    MAPS_DIR / "ipa_coverage_planning/intel_map.png",
    MAPS_DIR / "ipa_coverage_planning/Freiburg79_scan.png",
    MAPS_DIR / "ipa_coverage_planning/Freiburg101_scan.png",
    MAPS_DIR / "patrolling_sim/DIAG_floor1/DIAG_floor1.yaml",
    MAPS_DIR / "patrolling_sim/DIAG_labs/DIAG_labs.yaml",
)
WORLDS = ("warehouse", "corridor")
RESOLUTION_M = 0.05


def real_maps() -> dict[str, OccupancyGrid]:
    return dict(resolve_grid(str(path), RESOLUTION_M) for path in REAL_MAPS)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/map-quality-transfer"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    real = real_maps()
    worlds = dict(resolve_grid(w, RESOLUTION_M) for w in WORLDS)
    summary = []
    for train_name, grid in real.items():
        out = args.out / f"train-{train_name}"
        model = train_vae(grid, VAEConfig(seed=args.seed)).calibrated(grid)
        model.save(out / "model.pt")
        save_assessment(grid, model.assess(grid), out / "assessment", title=train_name)
        tests = [(n, g) for n, g in {**real, **worlds}.items() if n != train_name]
        rows, _ = write_bench(model, (train_name, grid), tests, out, seed=args.seed)
        h = model.history
        print(
            f"trained on {train_name}: {h.patches} patches, {len(h.val_loss)} epochs; wrote {out}"
        )
        summary += transfer_rows(rows, train_name, real)
    print(f"wrote {write_csv(args.out / 'transfer.csv', summary)}")
    print(f"wrote {plot_transfer(summary, list(real), args.out / 'transfer.png')}")


if __name__ == "__main__":
    main()
