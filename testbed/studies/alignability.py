"""Does low alignability predict and precede localisation error? Multi-lap closed-loop study.

:func:`run_study` drives a route of a world forth and back for several laps, steering on
MCL, once per seed. Every step's *actual* scan, placed at the MCL estimate, is scored by
every alignability metric against the robot's map (what an online monitor could compute;
``metrics_from="map"`` scores the expected scan at the true pose instead, what the map
predicted before driving). Per run and metric it reports Spearman's correlation with the
error, the ROC-AUC for "error above ``failure_m`` within ``horizon_s``", and Granger tests
metric -> error and the reverse on the metric's log scale (:func:`log_scale`,
:mod:`quality.granger`); over runs, Fisher's combination of the per-run p-values. The
repeated runs also check the Cramér-Rao layer: at each point of the route, the spread of
the MCL errors over runs should be at or above the bound (:func:`crb_check`).

:func:`write_study` writes ``correlation.csv``, ``granger.csv``, ``timeseries.csv``,
``crb.csv`` and ``series.png``; with ``monitor.enabled``, ``monitor.csv`` (ROC-AUC of each
introspection component, their leave-one-seed-out combination and, with a
``coral_classifier``, scan-to-scan CorAl, :func:`monitor_scores`) and
``monitor-combiner.json`` (the combiner fitted on all runs, for ``monitor.combiner``);
``runs.csv`` gives each run's outcome, distance, max error, collisions and recoveries.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import field_validator

from quality.alignability.layers import (
    LAYERS,
    AlignabilityConfig,
    MapContext,
    pose_metrics,
)
from quality.coral.classifier import AlignmentClassifier
from quality.granger import (
    GrangerConfig,
    granger_test,
    predictive_scores,
)
from testbed.experiments.alignability_layers import load_or_build
from testbed.experiments.metrics import travelled
from testbed.experiments.places import tour_path
from testbed.experiments.records import RunResult
from testbed.experiments.results import write_spec
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig, experiment_part, study_lidar
from testbed.figures.folder_page import write_folder_page
from testbed.figures.study import plot_series
from testbed.studies.monitor import (
    monitor_scores,
    scan_to_scan_checks,
    write_monitor_scores,
)
from testbed.studies.records import StudyRun
from worlds import LidarSpec, OccupancyGrid, Scan
from worlds.catalog import resolve_world
from worlds.config import Count, NonNegativeFloat, NonNegativeInt, PositiveFloat, stage
from worlds.errors import InputError

METRICS = (
    "alpha_nobili",
    "ndt_pos_std_m",
    "ndt_trace_m2",
    "ndt_yaw_std_rad",
    "ndt_logdet",
    "crb_pos_std_m",
    "crb_yaw_std_rad",
    "overlap",
)
# Poses per pose_metrics call (bounds the (poses, beams) arrays).
CHUNK = 2000
# Nobili alpha below this marks a metric event in the figure.
ALPHA_EVENT = 0.05
# Metrics that are fractions of the beams: floored at one beam's share on the log scale.
BEAM_FRACTIONS = ("alpha_nobili", "overlap")
# Already on a log scale.
LOG_METRICS = ("ndt_logdet",)


@stage("")
class StudyConfig(ExperimentConfig):
    """One study: the experiment spec's route driven for several laps, once per seed.

    ``route`` names the route to lap (the world's default route if ``None``); ``seed`` and
    ``path_xy`` must stay empty (set per run), and ``control.max_time_s`` is the time
    limit per lap.
    The lidar defaults to the source study's 6 m, cropped to provoke errors.

    Args:
        laps: Traversals of the route, alternately forth and back.
        seeds: One run per seed; the reported study's five by default.
        metrics_from: ``scan`` (each step's actual scan at the MCL estimate) or ``map``
            (the expected scan ray cast at the true pose).
        failure_m: Error above which a step is a failure (m), for the ROC-AUC.
        horizon_s: The ROC-AUC labels a step by a failure within this time ahead (s).
        crb_bin_m: Route-progress bin of the Cramér-Rao check (m of travel).
        granger: Resampling, filtering and levels of the Granger tests.
        alignability: Metric and NDT parameters.
    """

    # The study laps a route (no path) once per seed of ``seeds`` (no single seed).
    path_xy: None = None
    seed: None = None
    lidar: LidarSpec = field(default_factory=study_lidar)
    laps: Count = 4
    seeds: tuple[NonNegativeInt, ...] = (0, 1, 2, 3, 4)
    metrics_from: Literal["scan", "map"] = "scan"
    failure_m: PositiveFloat = 0.3
    horizon_s: NonNegativeFloat = 5.0
    crb_bin_m: PositiveFloat = 1.0
    granger: GrangerConfig = field(default_factory=GrangerConfig)
    alignability: AlignabilityConfig = field(default_factory=AlignabilityConfig)

    @field_validator("seeds")
    @classmethod
    def _distinct_seeds(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        if not value or len(set(value)) != len(value):
            raise ValueError("give at least one seed, each once")
        return value


@dataclass(frozen=True)
class CrbCheck:
    """The Cramér-Rao layer against the spread of MCL errors over repeated runs.

    Args:
        progress_m: ``(K,)`` centre of each route-progress bin (m of travel).
        error_std_m: ``(K,)`` worst-direction std of the position error over runs (m).
        bound_m: ``(K,)`` the CRB layer's worst-direction position std at the true
            poses (m), the median over runs.
        runs: ``(K,)`` runs that reached the bin.
        fraction_at_or_above: Fraction of bins whose error std is at or above the bound.
        fraction_constrained: The same over the bins where a single scan constrains
            every direction (the bound below half its cap). Where it does not (a long
            aisle seen by a short lidar), odometry carries the filter through and a
            single scan's bound is no limit.
    """

    progress_m: NDArray[np.float64]
    error_std_m: NDArray[np.float64]
    bound_m: NDArray[np.float64]
    runs: NDArray[np.int64]
    fraction_at_or_above: float
    fraction_constrained: float


@dataclass(frozen=True, eq=False)
class Study:
    """All runs of a study, with the combined tests and the CRB check (``None`` for one run)."""

    config: StudyConfig
    runs: tuple[StudyRun, ...]
    combined_p: dict[str, tuple[float, float]]
    crb: CrbCheck | None


def laps_route(tour: tuple[str, ...], laps: int) -> tuple[str, ...]:
    """The tour forth, back, forth... ``laps`` times, without repeating the turn points."""
    route = list(tour)
    for k in range(1, laps):
        route += list(tour[::-1] if k % 2 else tour)[1:]
    return tuple(route)


def lapped_config(config: StudyConfig, seed: int) -> ExperimentConfig:
    """The experiment driving the lapped route with one seed."""
    world = resolve_world(config.world)
    control = dataclasses.replace(config.control, max_time_s=config.time_limit_s * config.laps)
    if config.route is None and not world.routes:
        # A map without routes laps its automatic tour.
        grid = OccupancyGrid.from_world(world, config.grid_resolution_m)
        tour = tour_path(grid, config.robot.planning_radius_m, config.places)
        path = np.vstack(
            [tour] + [(tour[::-1] if k % 2 else tour)[1:] for k in range(1, config.laps)]
        )
        return experiment_part(
            config, path_xy=tuple(map(tuple, path.tolist())), seed=seed, control=control
        )
    name = config.route or world.default_route
    if name not in world.routes:
        raise InputError(
            f"unknown route {name!r}",
            field="route",
            hint=f"the world has {', '.join(sorted(world.routes)) or 'no routes'}",
        )
    path = world.poses(laps_route(world.routes[name], config.laps))[:, :2]
    return experiment_part(
        config, route=None, path_xy=tuple(map(tuple, path.tolist())), seed=seed, control=control
    )


def drive_laps(
    run: ExperimentConfig, progress: Callable[[float, float], None] | None = None
) -> tuple[RunResult, NDArray[np.float64]]:
    """One run and the ``(T, B)`` ranges of the scan of every row."""
    scans: list[NDArray[np.float64]] = []

    def observe(scan: Scan, _: NDArray[np.float64]) -> None:
        scans.append(scan.ranges_m)

    result = run_experiment(run, progress, observe)
    return result, np.array(scans)


def metric_series(
    context: MapContext, result: RunResult, ranges_m: NDArray[np.float64], metrics_from: str
) -> dict[str, NDArray[np.float64]]:
    """Every metric per step: the actual scan at the estimate, or the map's at the true pose."""
    if metrics_from == "scan":
        return chunked_metrics(context, result.pose_est, ranges_m)
    return chunked_metrics(context, result.pose_true)


def chunked_metrics(
    context: MapContext, poses: NDArray[np.float64], ranges_m: NDArray[np.float64] | None = None
) -> dict[str, NDArray[np.float64]]:
    """:data:`METRICS` at ``(T, 3)`` sensor poses, with the ``(T, B)`` scans there or the
    map's expected ones (``None``), :data:`CHUNK` poses per :func:`pose_metrics` call."""
    chunks = [
        pose_metrics(
            context,
            poses[k : k + CHUNK],
            None if ranges_m is None else ranges_m[k : k + CHUNK],
        )
        for k in range(0, len(poses), CHUNK)
    ]
    return {m: np.concatenate([c[m] for c in chunks]) for m in METRICS}


def log_scale(name: str, values: NDArray[np.float64], beams: int) -> NDArray[np.float64]:
    """A metric on the log scale its Granger test uses.

    The tests are linear, and the metrics are scales or ratios that span decades where
    localisation is weak: in a long aisle Nobili's alpha is 0.001 where one beam in a
    thousand sees the end wall and 0.01 where ten do, both ~0 on a linear scale next to
    the 0.5 of an open area. The log keeps that difference. Alpha and overlap are
    floored at one beam's share, ``1 / beams``, below which they cannot be told from 0;
    the log-determinant is already a log.
    """
    if name in LOG_METRICS:
        return values
    if name in BEAM_FRACTIONS:
        return np.log(np.maximum(values, 1.0 / beams))
    return np.log(np.maximum(values, np.finfo(float).tiny))


def analyse_run(
    seed: int,
    result: RunResult,
    metrics: dict[str, NDArray[np.float64]],
    config: StudyConfig,
    beams: int,
) -> StudyRun:
    """Correlation, ahead-of-time ROC-AUC (on the metric) and Granger tests (on its log
    scale, :func:`log_scale`) of one run, per metric."""
    distance = travelled(result.pose_true)
    horizon = round(config.horizon_s / config.dt_s)
    correlation, granger = {}, {}
    for name, values in metrics.items():
        correlation[name] = predictive_scores(
            values, result.error_m, LAYERS[name], config.failure_m, horizon_steps=horizon
        )
        try:
            granger[name] = granger_test(
                log_scale(name, values, beams), result.error_m, result.t_s, distance, config.granger
            )
        except InputError:
            continue
    return StudyRun(seed, result, metrics, correlation, granger)


def combine_granger(runs: tuple[StudyRun, ...]) -> dict[str, tuple[float, float]]:
    """Fisher's combination of the per-run p-values (independent seeds), both directions."""
    from scipy.stats import combine_pvalues

    out = {}
    for name in METRICS:
        tests = [r.granger[name] for r in runs if name in r.granger]
        if tests:
            forward = combine_pvalues([g.p_value for g in tests], method="fisher").pvalue
            reverse = combine_pvalues([g.reverse_p_value for g in tests], method="fisher").pvalue
            out[name] = (float(forward), float(reverse))
    return out


def crb_check(
    distance_m: Sequence[NDArray[np.float64]],
    error_xy: Sequence[NDArray[np.float64]],
    bound_m: Sequence[NDArray[np.float64]],
    bin_m: float,
    cap_m: float = math.inf,
) -> CrbCheck:
    """Compare the CRB with the spread of the position error over runs along the route.

    Rows of every run are binned by travelled distance, which indexes the same stretch
    of the route in every run. Per bin and run the error vector is averaged; the bins
    reached by at least three runs give the sample covariance of those vectors over
    runs, whose worst-direction std is compared with the median bound of the bin.

    Args:
        distance_m: Per run, ``(T,)`` travelled distance of each row (m).
        error_xy: Per run, ``(T, 2)`` position errors ``xy_est - xy_true`` (m).
        bound_m: Per run, ``(T,)`` the CRB's worst-direction position std at each true
            pose (m).
        bin_m: Bin length (m of travel).
        cap_m: The bound's cap for a direction no beam constrains (m); bins whose bound
            is below half of it count as constrained.

    Raises:
        InputError: Fewer than three runs.
    """
    if len(distance_m) < 3:
        raise InputError(
            f"the CRB check needs at least three runs, got {len(distance_m)}",
            field="seeds",
            hint="give three or more seeds",
        )
    n_runs = len(distance_m)
    n_bins = int(max(d[-1] for d in distance_m) // bin_m) + 1
    sums = np.zeros((n_runs, n_bins, 2))
    bound_sums = np.zeros((n_runs, n_bins))
    counts = np.zeros((n_runs, n_bins))
    for i, (d, e, c) in enumerate(zip(distance_m, error_xy, bound_m, strict=True)):
        b = (np.asarray(d) // bin_m).astype(np.int64)
        np.add.at(sums[i], b, e)
        np.add.at(bound_sums[i], b, c)
        np.add.at(counts[i], b, 1.0)
    reached = counts > 0
    safe = np.maximum(counts, 1.0)
    mean_err = sums / safe[..., None]
    bounds = np.where(reached, bound_sums / safe, np.nan)
    n = reached.sum(axis=0)
    keep = n >= 3
    e, r = mean_err[:, keep], reached[:, keep]
    mean = (e * r[..., None]).sum(axis=0) / n[keep][:, None]
    centred = np.where(r[..., None], e - mean, 0.0)
    cov = np.einsum("rki,rkj->kij", centred, centred) / (n[keep] - 1)[:, None, None]
    std = np.sqrt(np.maximum(np.linalg.eigvalsh(cov)[:, -1], 0.0))
    bound = np.nanmedian(bounds[:, keep], axis=0)
    centres = (np.flatnonzero(keep) + 0.5) * bin_m
    above = std >= bound
    constrained = bound < cap_m / 2.0
    return CrbCheck(
        centres,
        std,
        bound,
        n[keep].astype(np.int64),
        float(above.mean()) if above.size else math.nan,
        float(above[constrained].mean()) if constrained.any() else math.nan,
    )


def run_study(
    config: StudyConfig, progress: Callable[[int, float, float], None] | None = None
) -> Study:
    """Drive every seed's run, evaluate the metrics and the tests.

    Args:
        config: The study.
        progress: Called as ``progress(run_index, t_s, time_limit_s)`` while driving.
    """
    runs = []
    for i, seed in enumerate(config.seeds):
        tick = None if progress is None else (lambda t, limit, i=i: progress(i, t, limit))
        runs.append(study_run(config, seed, tick))
    return assemble_study(config, runs)


def study_run(
    config: StudyConfig,
    seed: int,
    progress: Callable[[float, float], None] | None = None,
    scan_to_scan: AlignmentClassifier | None = None,
    driven: tuple[RunResult, NDArray[np.float64]] | None = None,
) -> StudyRun:
    """One seed's lapped run with its metric series and tests (runs of a study may be
    driven apart and put together by :func:`assemble_study`); with ``scan_to_scan``, the
    baseline monitor scores the monitor's checks (:func:`scan_to_scan_checks`); with
    ``driven`` (a run and its ``(T, B)`` ranges, e.g. the mitigation study's), no drive."""
    result, ranges = driven or drive_laps(lapped_config(config, seed), progress)
    if scan_to_scan is not None:
        result = scan_to_scan_checks(result, ranges, config.lidar, scan_to_scan)
    context = MapContext.build(result.grid, config.lidar, config.alignability)
    metrics = metric_series(context, result, ranges, config.metrics_from)
    return analyse_run(seed, result, metrics, config, config.lidar.beams)


def assemble_study(config: StudyConfig, runs: Sequence[StudyRun]) -> Study:
    """The study of its runs: Fisher's combination and, over three runs or more, the CRB
    check."""
    runs = tuple(runs)
    crb = None
    if len(runs) >= 3:
        layers = load_or_build(runs[0].result.grid, config.lidar, config.alignability).map
        crb = crb_check(
            [r.distance_m for r in runs],
            [r.result.pose_est[:, :2] - r.result.pose_true[:, :2] for r in runs],
            [layers.value_at("crb_pos_std_m", r.result.pose_true[:, :2]) for r in runs],
            config.crb_bin_m,
            config.alignability.metrics.std_cap_m,
        )
    return Study(config, runs, combine_granger(runs), crb)


def write_study(study: Study, out: str | Path) -> dict[str, Path]:
    """Write the resolved spec, the study's CSVs, the first run's figure (with the Granger
    p-values, combined over runs when there are several) and ``index.html`` under ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"config": write_spec(study.config, out / "config.yaml")}
    corr_rows, granger_rows, series_rows = [], [], []
    for r in study.runs:
        for name in METRICS:
            s = r.correlation[name]
            corr_rows.append([r.seed, name, s.spearman_rho, s.spearman_p, s.auroc])
            if name in r.granger:
                g = r.granger[name]
                granger_rows.append([r.seed, name, "metric->error", g.lag, g.p_value])
                granger_rows.append([r.seed, name, "error->metric", g.lag, g.reverse_p_value])
        res = r.result
        values = np.column_stack(
            [res.t_s, r.distance_m, res.error_m, *(r.metrics[m] for m in METRICS)]
        )
        series_rows += [[r.seed, *row] for row in values.tolist()]
    for name, (forward, reverse) in study.combined_p.items():
        granger_rows.append(["fisher", name, "metric->error", "", forward])
        granger_rows.append(["fisher", name, "error->metric", "", reverse])
    paths.update(
        correlation=out / "correlation.csv",
        granger=out / "granger.csv",
        timeseries=out / "timeseries.csv",
    )
    _write_csv(
        paths["correlation"], ["seed", "metric", "spearman_rho", "p_value", "auroc"], corr_rows
    )
    _write_csv(paths["granger"], ["seed", "metric", "direction", "lag", "p_value"], granger_rows)
    _write_csv(paths["timeseries"], ["seed", "t_s", "distance_m", "error_m", *METRICS], series_rows)
    if study.crb is not None:
        c = study.crb
        paths["crb"] = out / "crb.csv"
        rows = [
            [*row, int(n)]
            for row, n in zip(
                np.column_stack([c.progress_m, c.error_std_m, c.bound_m]).tolist(),
                c.runs,
                strict=True,
            )
        ]
        _write_csv(paths["crb"], ["progress_m", "error_std_m", "crb_pos_std_m", "runs"], rows)
    scores, combiner = monitor_scores(study.runs, threshold=study.config.monitor.threshold)
    paths.update(write_monitor_scores(scores, combiner, out))
    paths["runs"] = out / "runs.csv"
    _write_csv(
        paths["runs"],
        ["seed", "outcome", "distance_m", "ape_max_m", "collisions", "recoveries", "avoided_steps"],
        [
            [
                r.seed,
                s.outcome,
                s.distance_m,
                s.ape_max_m,
                s.collisions,
                s.recoveries,
                s.avoided_steps,
            ]
            for r in study.runs
            for s in [r.result.summary()]
        ],
    )
    first = study.runs[0]
    paths["figure"] = plot_series(
        first.distance_m,
        first.result.error_m,
        first.metrics["alpha_nobili"],
        "alpha_nobili",
        out / "series.png",
        metric_event=ALPHA_EVENT,
        p_values=study.combined_p if len(study.runs) > 1 else _run_p_values(first),
    )
    paths["page"] = write_folder_page(out, f"Alignability vs error: {out.name}")
    return paths


def _run_p_values(run: StudyRun) -> dict[str, tuple[float, float]]:
    return {name: (g.p_value, g.reverse_p_value) for name, g in run.granger.items()}


def _write_csv(path: Path, header: list[str], rows: list[list[object]]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
