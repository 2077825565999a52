"""The map-quality benchmark: injected and mapping defects, per-cell and region scores.

:func:`bench_cases` injects every defect of :mod:`quality.maps.defects` into a training map
and held-out maps, adds the mapping defects of held-out laser logs (a registration
mistake and a missed loop closure, :mod:`testbed.studies.log_maps`), and scores on
each the VAE loss, the scene-normalised score (:mod:`quality.maps.vae`), the
mapping-defect detector if one is given and the two local baselines; :func:`write_bench`
writes ``scores.csv``, ``global_metrics.csv`` and the figures
(:mod:`testbed.figures.map_quality`). :func:`transfer_rows` summarises one
training map's held-out scores for the transfer table of ``scripts/map_quality_figures.py``.

Scores per method and case: per-cell ROC-AUC and average precision of the score map, IoU
of the flagged cells, and region precision and recall (:mod:`quality.maps.regions`): a
flagged region counts if it overlaps a defect cell, a defect region is found if a flagged
region overlaps it; ``precision_at_recall`` is the best precision of a top-k list of the
ranked regions that reaches :data:`REQUIRED_RECALL`. Every method is thresholded by the
same per-map rule, ``median + k MAD`` of its score over the damaged map's occupied cells
(:func:`quality.maps.vae.per_map_threshold`, k = :data:`PER_MAP_K`; the detector's
logit with its own k, :data:`quality.maps.detector.PER_MAP_K`, picked on the same tuning
log), so the IoUs and region scores need no labels.

The ``detector`` (:mod:`quality.maps.detector`) is trained on the registration mistakes
and missed loop closures of one or several training logs (other places than the test
maps) at the seeds :func:`training_seeds` (not the benchmark's seed): self-supervised, no
test map seen (:func:`self_supervised_detector`). With it comes ``kind_prior``, the
defect rate of each kind of cell (state and wall distance) over the same training maps
(:func:`quality.maps.observability.kind_prior_rates`): what the detector would score if it
had learned nothing but where in a map defects tend to fall.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from quality.maps.build import POSE_DEFECTS
from quality.maps.defects import (
    DEFECTS,
    DefectConfig,
    DefectedMap,
    FilatovMetrics,
    evaluation_domain,
    filatov_metrics,
    inject_defect,
    local_corner_density,
    local_occupied_proportion,
    score_cells,
)
from quality.maps.detector import PER_MAP_K as DETECTOR_PER_MAP_K
from quality.maps.detector import DefectDetector, DefectExample, DetectorConfig, train_detector
from quality.maps.regions import (
    RegionConfig,
    flag_regions,
    precision_at_recall,
    ranked_precision_recall,
)
from quality.maps.vae import MapQualityModel, per_map_threshold
from testbed.io.carmen import is_log
from testbed.studies.log_maps import LogMaps, MapBuildRun, log_maps, training_maps
from testbed.studies.records import BenchCase, ScoreRow
from worlds.errors import InputError
from worlds.grid import OccupancyGrid

METHODS = (
    "vae_loss",
    "vae_normalised",
    "local_occupied",
    "local_corners",
    "kind_prior",
    "detector",
)
# The methods a trained detector brings: its network and the kind prior of its training maps.
DETECTOR_METHODS = ("kind_prior", "detector")
# k of the per-map threshold rule, median + k MAD over the occupied cells: picked on the
# mapping defects of the ACES log with a model trained on Intel (README), not on a test map.
PER_MAP_K = 2.0
# First seed of the corrupted training maps of the detector (the test defects use the
# benchmark's seed, 0 by default).
DETECTOR_SEED_BASE = 1000
# The recall a ranked list of regions must reach for ``precision_at_recall``.
REQUIRED_RECALL = 0.8


@dataclass(frozen=True, eq=False)
class BenchMap:
    """A clean map of the benchmark and the mapping defects built from its log, if any.

    Args:
        name: Names its results files.
        grid: The clean map (synthetic defects are injected into it).
        mapping: Maps rebuilt from corrupted poses with their masks (held-out logs only).
    """

    name: str
    grid: OccupancyGrid
    mapping: tuple[DefectedMap, ...] = ()


def baseline_scores(grid: OccupancyGrid, window_cells: int) -> dict[str, NDArray[np.float32]]:
    """The two local baselines of a map, keyed like :data:`METHODS`."""
    return {
        "local_occupied": local_occupied_proportion(grid, window_cells).astype(np.float32),
        "local_corners": local_corner_density(grid, window_cells).astype(np.float32),
    }


def bench_cases(
    model: MapQualityModel,
    train: tuple[str, OccupancyGrid],
    tests: Sequence[BenchMap | tuple[str, OccupancyGrid]],
    defect_config: DefectConfig | None = None,
    seed: int = 0,
    defects: Sequence[str] = DEFECTS,
    regions: RegionConfig | None = None,
    per_map_k: float = PER_MAP_K,
    detector: DefectDetector | None = None,
) -> Iterator[BenchCase]:
    """Score every method on every defect of every map, one case at a time.

    A generator, so that a caller can write each case's figure and drop its arrays. Every
    method's flags are its score above the per-map threshold (the module doc).

    Args:
        model: A calibrated model (with a threshold and a reference).
        train: ``(name, grid)`` of the training map; it is scored too (``held_out`` false).
        tests: The held-out maps, ``(name, grid)`` or :class:`BenchMap` with mapping defects.
        defect_config: Sizes and strengths of the injected defects.
        seed: Seeds the injections; each map (by position) and defect gets its own stream.
        defects: Which defects to inject.
        regions: How flagged cells and defect cells are grouped into regions.
        per_map_k: k of the per-map threshold rule (the detector's is its own,
            :data:`quality.maps.detector.PER_MAP_K`).
        detector: A trained mapping-defect detector, scored as ``detector``; ``None``
            leaves it out.

    Yields:
        One :class:`BenchCase` per map and defect, maps in order (training map first), the
        injected defects of a map before its mapping defects.
    """
    if model.threshold is None or model.reference is None:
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
    regions = regions or RegionConfig()
    maps = [
        (BenchMap(*train), False),
        *((t if isinstance(t, BenchMap) else BenchMap(*t), True) for t in tests),
    ]
    for i, (bench_map, held_out) in enumerate(maps):
        clean = bench_map.grid
        clean_metrics = filatov_metrics(clean)
        injected = (
            # One stream per (seed, map, defect): a case does not depend on the others run.
            inject_defect(
                clean, d, np.random.default_rng([seed, i, DEFECTS.index(d)]), defect_config
            )
            for d in defects
        )
        for damaged in itertools.chain(injected, bench_map.mapping):
            scores = method_scores(model, damaged.grid, detector)
            domain = evaluation_domain(clean, damaged.grid)
            flags = {}
            rows = []
            for method, score in scores.items():  # a loop over the methods
                k = DETECTOR_PER_MAP_K if method == "detector" else per_map_k
                threshold = per_map_threshold(score, damaged.grid, k)
                flags[method] = (score > threshold) & domain
                _, ranks = flag_regions(score, flags[method], threshold, regions)
                precision, recall, n_regions, n_truth = ranked_precision_recall(
                    ranks, damaged.mask, regions
                )
                c = score_cells(score, damaged.mask, domain, flags[method])
                rows.append(
                    ScoreRow(
                        bench_map.name,
                        damaged.defect,
                        method,
                        c.auroc,
                        c.average_precision,
                        c.iou,
                        held_out,
                        float(precision[-1]) if n_regions else math.nan,
                        float(recall[-1]) if n_regions else (0.0 if n_truth else math.nan),
                        n_regions,
                        n_truth,
                        precision_at_recall(precision, recall, REQUIRED_RECALL),
                    )
                )
            yield BenchCase(
                bench_map.name,
                held_out,
                damaged,
                scores,
                flags,
                tuple(rows),
                clean_metrics,
                filatov_metrics(damaged.grid),
            )


def method_scores(
    model: MapQualityModel, grid: OccupancyGrid, detector: DefectDetector | None = None
) -> dict[str, NDArray[np.float32]]:
    """``(H, W)`` score map of every method of :data:`METHODS` on one map (those of
    :data:`DETECTOR_METHODS` only with a detector, ``kind_prior`` only if it has one)."""
    loss = model.loss_map(grid)
    scores = {
        "vae_loss": loss,
        "vae_normalised": model.normalised_map(grid, loss),
        **baseline_scores(grid, model.config.patch_size),
    }
    if detector is not None:
        prior = detector.kind_prior(grid)
        if prior is not None:
            scores["kind_prior"] = prior
        scores["detector"] = detector.score_map(grid)
    return scores


def training_seeds(n: int) -> list[int]:
    """The ``n`` corruption seeds of the detector's training maps: :data:`DETECTOR_SEED_BASE`
    onwards, apart from the seeds of the benchmark's test defects."""
    return list(range(DETECTOR_SEED_BASE, DETECTOR_SEED_BASE + n))


def self_supervised_detector(
    logs: Sequence[str | Path],
    seeds: Sequence[int],
    run: MapBuildRun | None = None,
    config: DetectorConfig | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> DefectDetector:
    """Train the mapping-defect detector on the training logs' own corrupted maps.

    Each seed gives one registration mistake and one missed loop closure of every log
    (:func:`~testbed.studies.log_maps.training_maps`); the detector learns their
    masks (:func:`quality.maps.detector.train_detector`). Only the training logs are read.

    Args:
        logs: The training CARMEN logs (maps of other places than the test maps).
        seeds: Seeds of the corruptions (use other seeds than the test defects').
        run: How the logs are mapped and their poses corrupted.
        config: Network and schedule of the detector.
        progress: ``progress(stage, done, total)``, stage ``"build <log>"`` (scans) then
            ``"train"`` (steps).

    Raises:
        InputError: No log; as :func:`~testbed.studies.log_maps.training_maps` and
            :func:`~quality.maps.detector.train_detector`.
    """
    if not len(logs):
        raise InputError("no log to train the detector on", field="detector_logs")
    examples = []
    for log in logs:  # a loop over the training logs
        stage = f"build {Path(log).name}"
        maps = training_maps(
            log, seeds, run, None if progress is None else lambda d, t, s=stage: progress(s, d, t)
        )
        examples += [
            DefectExample(m.damaged, m.mask, evaluation_domain(m.clean, m.damaged))
            for m in maps
            if m.damaged is not None and m.mask is not None
        ]
    return train_detector(
        examples,
        config,
        progress=None if progress is None else lambda d, t: progress("train", d, t),
    )


def mapping_defects(maps: Sequence[LogMaps]) -> tuple[DefectedMap, ...]:
    """The damaged maps of :func:`~testbed.studies.log_maps.log_maps` as bench defects.

    The region of each is the bounding box of its mask (what the bench figure crops to).
    """
    out = []
    for m in maps:  # a loop over the one or two defects of a log
        if m.damaged is None or m.mask is None or m.corruption is None:
            continue
        rows, cols = np.nonzero(m.mask)
        box = np.array([[rows.min(), cols.min(), rows.max() + 1, cols.max() + 1]])
        out.append(DefectedMap(m.corruption.defect, m.damaged, m.mask, box))
    return tuple(out)


def bench_map(
    spec: str, load_grid: Callable[[str], tuple[str, OccupancyGrid]], run: MapBuildRun | None = None
) -> BenchMap:
    """A held-out map: a CARMEN log (its clean map and both mapping defects) or any map.

    Args:
        spec: A log (:func:`~testbed.io.carmen.is_log`) or what ``load_grid`` reads.
        load_grid: Reads a map that is not a log, as ``(name, grid)``.
        run: How logs are mapped and their poses corrupted.
    """
    if not is_log(spec):
        return BenchMap(*load_grid(spec))
    maps = log_maps(spec, POSE_DEFECTS, run)
    return BenchMap(maps[0].name, maps[0].clean, mapping_defects(maps))


def write_bench(
    model: MapQualityModel,
    train: tuple[str, OccupancyGrid],
    tests: Sequence[BenchMap | tuple[str, OccupancyGrid]],
    out: Path,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    detector: DefectDetector | None = None,
) -> tuple[list[ScoreRow], list[Path]]:
    """Run :func:`bench_cases` and write its results under ``out``.

    Writes ``scores.csv`` (the fields of :class:`ScoreRow`),
    ``global_metrics.csv`` (Filatov metrics of every clean and damaged map), one
    ``<map>_defects.png`` per map, ``auroc.png`` and ``index.html`` (all of them on a page).

    Returns:
        The score rows and the files written.
    """
    from testbed.figures.folder_page import write_folder_page
    from testbed.figures.map_quality import plot_bench_map, plot_bench_summary

    rows: list[ScoreRow] = []
    metrics: list[dict[str, object]] = []
    files: list[Path] = []
    total = (1 + len(tests)) * len(DEFECTS) + sum(
        len(t.mapping) for t in tests if isinstance(t, BenchMap)
    )
    cases = bench_cases(model, train, tests, seed=seed, detector=detector)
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
    files.append(write_folder_page(out, f"Map-quality benchmark: {out.name}"))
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


def unique_names(taken: Collection[str], maps: Sequence[BenchMap]) -> list[BenchMap]:
    """The maps with ``-2``, ``-3``... appended to names in ``taken`` or used before them
    (the results files are named after the maps)."""
    used = list(taken)
    out = []
    for m in maps:
        unique, k = m.name, 1
        while unique in used:
            k += 1
            unique = f"{m.name}-{k}"
        used.append(unique)
        out.append(dataclasses.replace(m, name=unique))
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
    for defect in dict.fromkeys(r.defect for r in rows):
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
