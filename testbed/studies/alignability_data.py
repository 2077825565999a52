"""Does low alignability precede localisation error on real robot data? The alignability
study (:mod:`testbed.studies.alignability`) on a replay instead of a simulated drive.

A bag or CARMEN log is replayed in its map (:mod:`testbed.io.replay`, the spec's
localiser). Along the replay the map's alignability metrics are evaluated at the
estimate: the expected scan ray cast from where the lidar sits at the estimate, with the
data's beams and field of view, so the metric says what the *map* offers there (the
source study's layer), not how well this scan happened to fit. The error comes from the
data's reference:

- **ground truth** (a bag's truth topic): the position error at every scan;
- **relations** (the SLAM benchmark's ``.relations``): the translational error of each
  relation no longer than :data:`MAX_RELATION_S`, the drift over a short stretch, placed
  at its second stamp (relations sharing it are averaged). Longer relations compare
  places far apart, whose error is the map's own inconsistency, not the localiser's
  error there.

Then, as in the simulated study: Spearman's correlation and the ahead-of-time ROC-AUC of
each metric against the error, and Granger tests metric -> error and the reverse on the
metric's log scale (:func:`~testbed.studies.alignability.log_scale`). The error of a real
run is small and its failures rare, so the ROC-AUC's threshold is the error's 90th
percentile (:data:`FAILURE_QUANTILE`) instead of a fixed distance.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quality.alignability.layers import LAYERS, AlignabilityConfig, MapContext
from quality.granger import GrangerConfig, GrangerResult, granger_test, predictive_scores
from testbed.experiments.metrics import travelled
from testbed.experiments.spec import ExperimentConfig
from testbed.io.replay import Replay
from testbed.studies.alignability import METRICS, chunked_metrics, log_scale
from worlds import LidarSpec
from worlds.errors import InputError
from worlds.se2 import compose

# Relations longer than this (s) are left out of the error series (see the docstring).
MAX_RELATION_S = 5.0
# The ROC-AUC's failure threshold: this quantile of the run's error.
FAILURE_QUANTILE = 0.9
# The ROC-AUC labels a point by a failure within this time ahead (s).
HORIZON_S = 5.0


@dataclass(frozen=True)
class DataStudy:
    """The alignability metrics against a replay's error.

    Args:
        reference: ``truth`` or ``relations``.
        t_s: ``(N,)`` stamps of the error series (s).
        error_m: ``(N,)`` its errors (m).
        distance_m: ``(N,)`` travelled distance of the estimate there (m).
        metrics: ``{metric: (N,)}`` at the estimate nearest each stamp.
        failure_m: The ROC-AUC's threshold (m).
        correlation: ``{metric: PredictiveScores}``.
        granger: ``{metric: GrangerResult}`` (a metric that cannot be tested is absent).
    """

    reference: str
    t_s: NDArray[np.float64]
    error_m: NDArray[np.float64]
    distance_m: NDArray[np.float64]
    metrics: dict[str, NDArray[np.float64]]
    failure_m: float
    correlation: dict
    granger: dict[str, GrangerResult]


def error_series(
    replay: Replay, relations: str | Path | None
) -> tuple[str, NDArray[np.float64], NDArray[np.float64], NDArray[np.intp]]:
    """The reference, the error series' stamps and errors, and the replay's scan index at
    each (see the module docstring).

    Raises:
        InputError: The replay has neither ground truth nor relations, or no relation
            short enough.
    """
    if replay.result is not None:
        return "truth", replay.t_s, np.asarray(replay.result.error_m), np.arange(len(replay.t_s))
    if relations is None:
        raise InputError(
            "the data has no reference to measure the error by",
            field="--relations",
            hint="give the data's .relations file, or data with a ground-truth topic",
        )
    from testbed.io.relations import read_relations, relation_errors

    rel = read_relations(relations)
    trans, _ = relation_errors(rel, replay.t_s, replay.pose_est, relations)
    short = rel.t2_s - rel.t1_s <= MAX_RELATION_S
    if not short.any():
        raise InputError(
            f"no relation spans {MAX_RELATION_S} s or less",
            source=relations,
            hint="the error series is built from short relations",
        )
    t_s, inverse = np.unique(rel.t2_s[short], return_inverse=True)
    error = np.bincount(inverse, trans[short]) / np.bincount(inverse)
    index = np.clip(np.searchsorted(replay.t_s, t_s), 0, len(replay.t_s) - 1)
    return "relations", t_s, error, index


def data_lidar(angles_rad: NDArray[np.float64], like: LidarSpec) -> LidarSpec:
    """The lidar of the data's scans (their beam count and field of view, evenly spread)
    with ``like``'s range, noise and mount."""
    span = float(angles_rad[-1] - angles_rad[0])
    step = span / max(len(angles_rad) - 1, 1)
    full = span + step >= 2.0 * np.pi - 1e-6
    fov = 2.0 * np.pi if full else max(span, 1e-6)
    return replace(like, beams=len(angles_rad), fov_rad=fov)


def study_replay(
    replay: Replay,
    relations: str | Path | None = None,
    alignability: AlignabilityConfig | None = None,
    granger: GrangerConfig | None = None,
) -> DataStudy:
    """The metrics at the replay's estimates against its error.

    Args:
        replay: The replayed data (in its map).
        relations: The data's relations, when it has no ground truth.
        alignability: Metric and NDT parameters.
        granger: Resampling, filtering and levels of the Granger tests.
    """
    reference, t_s, error, index = error_series(replay, relations)
    lidar = data_lidar(replay.scan_angles_rad, replay.lidar)
    context = MapContext.build(replay.grid, lidar, alignability or AlignabilityConfig())
    poses = replay.pose_est[index]
    if lidar.mounted:
        poses = compose(poses, np.asarray(lidar.mount, dtype=float))
    metrics = chunked_metrics(context, poses)
    distance = travelled(replay.pose_est)[index]
    failure_m = float(np.quantile(error, FAILURE_QUANTILE))
    step_s = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 1.0
    horizon = round(HORIZON_S / step_s)
    correlation, tests = {}, {}
    for name, values in metrics.items():
        correlation[name] = predictive_scores(
            values, error, LAYERS[name], failure_m, horizon_steps=horizon
        )
        try:
            tests[name] = granger_test(
                log_scale(name, values, lidar.beams), error, t_s, distance, granger
            )
        except InputError:
            continue
    return DataStudy(reference, t_s, error, distance, metrics, failure_m, correlation, tests)


def run_data_study(
    data: str | Path,
    map_yaml: str | Path | None,
    config: ExperimentConfig,
    out: str | Path,
    relations: str | Path | None = None,
    initial_pose: ArrayLike | None = None,
    alignability: AlignabilityConfig | None = None,
    granger: GrangerConfig | None = None,
) -> tuple[DataStudy, Replay, dict[str, Path]]:
    """Replay ``data`` with the spec's localiser from ``initial_pose`` (or the start
    ``testbed replay`` finds) into ``out/replay``, study it (:func:`study_replay`) and write
    the study into ``out``."""
    from testbed.io.any_data import replay_data

    out = Path(out)
    replay = replay_data(data, config, out / "replay", map_yaml, initial_pose, relations=relations)
    study = study_replay(replay, relations, alignability, granger)
    return study, replay, write_data_study(study, out)


def write_data_study(study: DataStudy, out: str | Path) -> dict[str, Path]:
    """``timeseries.csv`` (stamp, distance, error, every metric) and ``granger.csv``
    (per metric: Spearman's rho, ROC-AUC, both Granger p-values and the lag)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"timeseries": out / "timeseries.csv", "granger": out / "granger.csv"}
    columns = [study.t_s, study.distance_m, study.error_m, *(study.metrics[m] for m in METRICS)]
    with paths["timeseries"].open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["t_s", "distance_m", "error_m", *METRICS])
        writer.writerows(zip(*columns, strict=True))
    with paths["granger"].open("w", newline="") as f:
        writer = csv.writer(f)
        header = ["metric", "spearman_rho", "auroc", "p_metric_to_error", "p_error_to_metric"]
        writer.writerow([*header, "lag"])
        for name in METRICS:
            c, g = study.correlation[name], study.granger.get(name)
            tested = [np.nan, np.nan, 0] if g is None else [g.p_value, g.reverse_p_value, g.lag]
            writer.writerow([name, c.spearman_rho, c.auroc, *tested])
    return paths
