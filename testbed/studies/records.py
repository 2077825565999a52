"""What the studies produce and the figures draw: one seed's run of the alignability study
(:class:`StudyRun`), a point of CorAl's accuracy curve (:class:`AccuracyRow`) and the
map-quality benchmark's rows and cases (:class:`ScoreRow`, :class:`BenchCase`).

They live below both, so a figure imports the records it draws and never the study that
made them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from quality.granger import GrangerResult, PredictiveScores
from quality.maps.defects import DefectedMap, FilatovMetrics
from testbed.experiments.metrics import travelled
from testbed.experiments.records import RunResult


@dataclass(frozen=True, eq=False)
class StudyRun:
    """One seed's run with its metric series.

    Args:
        seed: The run's seed.
        result: The closed-loop run.
        metrics: ``{metric: (T,) values}`` per step.
        correlation: ``{metric: scores}`` per metric.
        granger: ``{metric: GrangerResult}``; a metric the test cannot use (constant
            after filtering, too short a run) is missing.
    """

    seed: int
    result: RunResult
    metrics: dict[str, NDArray[np.float64]]
    correlation: dict[str, PredictiveScores]
    granger: dict[str, GrangerResult]

    @property
    def distance_m(self) -> NDArray[np.float64]:
        """``(T,)`` travelled distance per step (m)."""
        return travelled(self.result.pose_true)


@dataclass(frozen=True)
class AccuracyRow:
    """One point of an accuracy-vs-error curve.

    Args:
        method: Scorer name (``coral``, ``p2p``, ``p2l``, ``ndt``).
        pair_kind: ``consecutive`` or ``distant``.
        error_m: Translation error of the misaligned half (m).
        accuracy: Balanced accuracy on aligned pairs and pairs misaligned by ``error_m``.
        accuracy_aligned: Share of aligned pairs called aligned.
        accuracy_misaligned: Share of misaligned pairs called misaligned.
        n: Test pairs.
        train: Names of the training scan sets, ``+``-joined.
        test: Names of the test scan sets, ``+``-joined.
    """

    method: str
    pair_kind: str
    error_m: float
    accuracy: float
    accuracy_aligned: float
    accuracy_misaligned: float
    n: int
    train: str
    test: str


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
    region_precision: float = math.nan
    region_recall: float = math.nan
    regions: int = 0
    defect_regions: int = 0
    precision_at_recall: float = math.nan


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
