"""Does low alignability precede localisation error? Granger tests on a multi-lap warehouse run.

Drives the shipped warehouse's ``tour`` route forth and back for several laps with the
lidar cropped to 6 m (to provoke errors, as the source study did), steering on MCL;
evaluates every alignability metric at the true pose of each step (the expected scan
cast from the map); and tests, per metric, Spearman correlation, ROC-AUC for "error >
0.3 m within the next 5 s" and Granger causality metric -> error (and the reverse).
Writes ``correlation.csv``, ``granger.csv``, ``timeseries.csv`` and ``series.png`` under
``--out`` and prints the table::

    .venv/bin/python scripts/granger_warehouse.py --laps 4 --seed 0
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from quality.alignability_map import LAYERS, AlignabilityConfig, MapContext, pose_metrics
from quality.granger import GrangerConfig, granger_test, plot_series, predictive_scores
from testbed.experiment import ExperimentConfig, run_experiment
from worlds.catalog import resolve_world

METRICS = (
    "alpha_nobili",
    "ndt_pos_std_m",
    "ndt_trace_m2",
    "ndt_yaw_std_rad",
    "ndt_logdet",
    "crb_pos_std_m",
    "overlap",
)
LIDAR_RANGE_M = 6.0
FAILURE_M = 0.3
HORIZON_S = 5.0
# Poses per pose_metrics call (bounds the (poses, beams) arrays).
CHUNK = 2000


def laps_route(tour: tuple[str, ...], laps: int) -> tuple[str, ...]:
    """The tour forth, back, forth... ``laps`` times, without repeating the turn points."""
    route = list(tour)
    for k in range(1, laps):
        route += list(tour[::-1] if k % 2 else tour)[1:]
    return tuple(route)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laps", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--lidar-range", type=float, default=LIDAR_RANGE_M)
    parser.add_argument("--out", type=Path, default=Path("results/granger_warehouse"))
    args = parser.parse_args()

    world = resolve_world("warehouse")
    route = laps_route(world.routes["tour"], args.laps)
    laps_world = dataclasses.replace(world, routes={"laps": route, **world.routes})
    world_file = laps_world.save(args.out / "warehouse_laps.yaml")
    base = ExperimentConfig()
    config = dataclasses.replace(
        base,
        world=str(world_file),
        route="laps",
        seed=args.seed,
        lidar=dataclasses.replace(base.lidar, max_range_m=args.lidar_range),
        control=dataclasses.replace(base.control, max_time_s=600.0 * args.laps),
    )
    with Progress(transient=True) as bar:
        task = bar.add_task("drive", total=config.time_limit_s)
        result = run_experiment(config, progress=lambda t, _: bar.update(task, completed=t))

    context = MapContext.build(result.grid, config.lidar, AlignabilityConfig())
    chunks = [
        pose_metrics(context, result.pose_true[k : k + CHUNK])
        for k in range(0, len(result.pose_true), CHUNK)
    ]
    values = {m: np.concatenate([c[m] for c in chunks]) for m in METRICS}
    steps = np.diff(result.pose_true[:, :2], axis=0)
    distance = np.r_[0.0, np.cumsum(np.hypot(steps[:, 0], steps[:, 1]))]
    horizon = round(HORIZON_S / config.dt_s)
    gconfig = GrangerConfig()

    table = Table(
        title=f"warehouse, {args.laps} laps, lidar {args.lidar_range:g} m: "
        f"{result.distance_m:.0f} m, APE rmse {result.summary()['ape_rmse_m']:.2f} m, "
        f"{result.outcome}"
    )
    for col in ("metric", "spearman rho", "AUROC", "lag", "p metric->error", "p error->metric"):
        table.add_column(col, justify="left" if col == "metric" else "right")
    corr_rows, granger_rows = [], []
    for name in METRICS:
        scores = predictive_scores(
            values[name], result.error_m, LAYERS[name], FAILURE_M, horizon_steps=horizon
        )
        g = granger_test(values[name], result.error_m, result.t_s, distance, gconfig)
        corr_rows.append([name, scores.spearman_rho, scores.spearman_p, scores.auroc])
        granger_rows.append([name, "metric->error", g.lag, g.p_value])
        granger_rows.append([name, "error->metric", g.lag, g.reverse_p_value])
        table.add_row(
            name,
            f"{scores.spearman_rho:.3f}",
            f"{scores.auroc:.3f}",
            str(g.lag),
            f"{g.p_value:.2e}" + (" *" if g.causes else ""),
            f"{g.reverse_p_value:.2e}",
        )
    Console(width=120).print(table)
    print(f"* rejects 'no Granger causality' at {gconfig.alpha}; chi-square SSR test")

    out = args.out
    _write_csv(out / "correlation.csv", ["metric", "spearman_rho", "p_value", "auroc"], corr_rows)
    _write_csv(out / "granger.csv", ["metric", "direction", "lag", "p_value"], granger_rows)
    columns = ["t_s", "distance_m", "error_m", *METRICS]
    series = np.column_stack([result.t_s, distance, result.error_m, *values.values()])
    _write_csv(out / "timeseries.csv", columns, series.tolist())
    figure = plot_series(
        distance, result.error_m, values["alpha_nobili"], "alpha_nobili", out / "series.png",
        metric_event=0.05,
    )  # fmt: skip
    print(f"wrote {out}/correlation.csv, granger.csv, timeseries.csv, {figure.name}")


def _write_csv(path: Path, header: list[str], rows: list[list[object]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)


if __name__ == "__main__":
    main()
