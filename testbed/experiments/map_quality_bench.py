"""The map-quality benchmark: injected defects, per-cell scores, baselines, results files.

:func:`bench_cases` injects every defect of :mod:`quality.map_defects` into a training map
and held-out maps and scores the VAE (:mod:`quality.map_quality`) and the two local
baselines on each; :func:`write_bench` writes ``scores.csv``, ``global_metrics.csv`` and
the figures (:mod:`testbed.figures.map_quality`). :func:`transfer_rows` summarises one
training map's held-out scores for the transfer table of ``scripts/map_quality_figures.py``.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from quality.map_defects import (
    DEFECTS,
    DefectConfig,
    DefectedMap,
    FilatovMetrics,
    evaluation_domain,
    filatov_metrics,
    inject_defect,
    local_corner_density,
    local_occupied_proportion,
    percentile_threshold,
    score_cells,
)
from quality.map_quality import MapQualityModel
from worlds.errors import InputError
from worlds.grid import OccupancyGrid

METHODS = ("vae_loss", "local_occupied", "local_corners")


@dataclass(frozen=True)
class ScoreRow:
    """One line of ``scores.csv``: one method on one defect of one map."""

    map: str
    defect: str
    method: str
    auroc: float
    average_precision: float
    iou: float
    held_out: bool


@dataclass(frozen=True, eq=False)
class BenchCase:
    """Everything about one damaged map, for its scores and its figure.

    Args:
        map: Name of the clean map.
        held_out: False for the training map.
        damaged: The map with its injected defect and ground truth.
        scores: ``(H, W)`` score map per method of :data:`METHODS`.
        flags: ``(H, W)`` flagged cells per method.
        rows: The per-method scores.
        clean_metrics: Filatov metrics of the clean map.
        metrics: Filatov metrics of the damaged map.
    """

    map: str
    held_out: bool
    damaged: DefectedMap
    scores: dict[str, NDArray[np.float32]]
    flags: dict[str, NDArray[np.bool_]]
    rows: tuple[ScoreRow, ...]
    clean_metrics: FilatovMetrics
    metrics: FilatovMetrics


def baseline_scores(grid: OccupancyGrid, window_cells: int) -> dict[str, NDArray[np.float32]]:
    """The two local baselines of a map, keyed like :data:`METHODS`."""
    return {
        "local_occupied": local_occupied_proportion(grid, window_cells).astype(np.float32),
        "local_corners": local_corner_density(grid, window_cells).astype(np.float32),
    }


def bench_cases(
    model: MapQualityModel,
    train: tuple[str, OccupancyGrid],
    tests: Sequence[tuple[str, OccupancyGrid]],
    defect_config: DefectConfig | None = None,
    seed: int = 0,
    defects: Sequence[str] = DEFECTS,
) -> Iterator[BenchCase]:
    """Score the VAE and the baselines on every defect of every map, one case at a time.

    A generator, so that a caller can write each case's figure and drop its arrays.
    Thresholds: tau_L is the model's (calibrate it on the clean training map); each
    baseline gets its own threshold at the same percentile of its score on the clean
    training map, so the IoUs compare like with like.

    Args:
        model: A calibrated model.
        train: ``(name, grid)`` of the training map; it is scored too (``held_out`` false).
        tests: ``(name, grid)`` of the held-out maps.
        defect_config: Sizes and strengths of the defects.
        seed: Seeds the injections; each map (by position) and defect gets its own stream.
        defects: Which defects to inject.

    Yields:
        One :class:`BenchCase` per map and defect, maps in order (training map first).
    """
    if model.threshold is None:
        raise InputError(
            "the model has no threshold tau_L", field="threshold", hint="calibrate it first"
        )
    for defect in defects:
        if defect not in DEFECTS:
            raise InputError(
                f"unknown defect {defect!r}",
                field="defects",
                hint=f"use some of {', '.join(DEFECTS)}",
            )
    n = model.config.patch_size
    pct = model.config.threshold_percentile
    train_grid = train[1]
    thresholds = {
        "vae_loss": model.threshold,
        **{
            name: percentile_threshold(score, ~train_grid.unknown, pct)
            for name, score in baseline_scores(train_grid, n).items()
        },
    }
    maps = [(train[0], train_grid, False), *((name, g, True) for name, g in tests)]
    for i, (name, clean, held_out) in enumerate(maps):
        clean_metrics = filatov_metrics(clean)
        for defect in defects:
            # One stream per (seed, map, defect): a case does not depend on the others run.
            rng = np.random.default_rng([seed, i, DEFECTS.index(defect)])
            damaged = inject_defect(clean, defect, rng, defect_config)
            scores = {"vae_loss": model.loss_map(damaged.grid), **baseline_scores(damaged.grid, n)}
            flags = {k: s > thresholds[k] for k, s in scores.items()}
            domain = evaluation_domain(clean, damaged.grid)
            rows = []
            for method, score in scores.items():  # a loop over the three methods
                c = score_cells(score, damaged.mask, domain, flags[method])
                rows.append(
                    ScoreRow(name, defect, method, c.auroc, c.average_precision, c.iou, held_out)
                )
            yield BenchCase(
                name,
                held_out,
                damaged,
                scores,
                flags,
                tuple(rows),
                clean_metrics,
                filatov_metrics(damaged.grid),
            )


def write_bench(
    model: MapQualityModel,
    train: tuple[str, OccupancyGrid],
    tests: Sequence[tuple[str, OccupancyGrid]],
    out: Path,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[ScoreRow], list[Path]]:
    """Run :func:`bench_cases` and write its results under ``out``.

    Writes ``scores.csv`` (map, defect, method, auroc, average_precision, iou, held_out),
    ``global_metrics.csv`` (Filatov metrics of every clean and damaged map), one
    ``<map>_defects.png`` per map and ``auroc.png``.

    Returns:
        The score rows and the files written.
    """
    from testbed.figures.map_quality import plot_bench_map, plot_bench_summary

    rows: list[ScoreRow] = []
    metrics: list[dict[str, object]] = []
    files: list[Path] = []
    total = (1 + len(tests)) * len(DEFECTS)
    cases = bench_cases(model, train, tests, seed=seed)
    for name, group in itertools.groupby(cases, key=lambda case: case.map):
        per_map = []
        for case in group:
            if not per_map:
                metrics.append(metrics_row(name, "clean", case.clean_metrics))
            metrics.append(metrics_row(name, case.damaged.defect, case.metrics))
            rows.extend(case.rows)
            per_map.append(case)
            if progress is not None:
                progress(len(rows) // len(case.rows), total)
        files.append(plot_bench_map(per_map, out / f"{name}_defects.png"))
    files.insert(0, write_csv(out / "global_metrics.csv", metrics))
    files.insert(0, write_csv(out / "scores.csv", [dataclasses.asdict(r) for r in rows]))
    files.append(plot_bench_summary(rows, out / "auroc.png"))
    return rows, files


def metrics_row(name: str, defect: str, m: FilatovMetrics) -> dict[str, object]:
    """One line of ``global_metrics.csv``: a map, its defect (or ``clean``) and its metrics."""
    return {"map": name, "defect": defect, **dataclasses.asdict(m)}


def write_csv(path: Path, rows: Sequence[dict[str, object]]) -> Path:
    """Write dict rows (same keys) as CSV; floats with repr precision, NaN as ``nan``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path


def unique_names(
    taken: Collection[str], maps: Sequence[tuple[str, OccupancyGrid]]
) -> list[tuple[str, OccupancyGrid]]:
    """The maps with ``-2``, ``-3``... appended to names in ``taken`` or used before them
    (the results files are named after the maps)."""
    used = list(taken)
    out = []
    for name, grid in maps:
        unique, k = name, 1
        while unique in used:
            k += 1
            unique = f"{name}-{k}"
        used.append(unique)
        out.append((unique, grid))
    return out


def transfer_rows(
    rows: Sequence[ScoreRow], train_name: str, real_names: Collection[str]
) -> list[dict[str, object]]:
    """Mean held-out scores of one training map per defect and method (``transfer.csv``).

    Args:
        rows: The score rows of the training map's benchmark (:func:`write_bench`).
        train_name: The training map.
        real_names: The held-out maps that are real (``*_real`` columns average those).
    """
    out: list[dict[str, object]] = []
    for defect in DEFECTS:
        for method in dict.fromkeys(r.method for r in rows):
            sel = [r for r in rows if r.held_out and r.defect == defect and r.method == method]
            real_sel = [r for r in sel if r.map in real_names]
            out.append(
                {
                    "train": train_name,
                    "defect": defect,
                    "method": method,
                    "auroc_real": np.mean([r.auroc for r in real_sel]),
                    "auroc_min_real": np.min([r.auroc for r in real_sel]),
                    "auroc_all": np.mean([r.auroc for r in sel]),
                    "average_precision_all": np.mean([r.average_precision for r in sel]),
                    "iou_all": np.nanmean([r.iou for r in sel]),
                }
            )
    return out
