"""Scoring the introspection monitor: ROC-AUC of each component against the true error.

:func:`score_monitor` takes, per run, the monitor's logged components (NaN rows where it
did not check), the true position error and scan-to-scan CorAl's P(aligned) on the same
steps (:func:`scan_to_scan_p`, the baseline monitor), and reports for "error above
``e``" (0.3 and 0.1 m by default) the ROC-AUC of every component and moving average
(:data:`~testbed.localisation.introspection.FEATURES`), of their combination scored
leave-one-seed-out (each run by a combiner fitted on the other runs) and of the baseline,
with the flag rates on the steps whose error is below 0.1 m. :func:`monitor_scores` does
the same for the alignability study's runs; :func:`write_monitor_scores` writes
``monitor.csv`` and ``monitor-combiner.json`` (the combiner fitted on all runs).
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from quality.coral.classifier import AlignmentClassifier
from testbed.experiments.records import CORAL_FLAG, RunResult
from testbed.localisation.coral_monitor import CoralMonitor
from testbed.localisation.introspection import FEATURES, Combiner, fit_combiner, monitor_features
from worlds import LidarSpec, Scan
from worlds.errors import InputError
from worlds.records import frozen_array

if TYPE_CHECKING:
    from testbed.studies.records import StudyRun

# The monitor is scored for "error above" each of these (m).
MONITOR_ERRORS_M = (0.3, 0.1)
# Steps below this error are the good ones whose flag rate the monitor scores report (m).
GOOD_ERROR_M = 0.1


def scan_to_scan_p(
    checked: NDArray[np.bool_],
    pose_est: NDArray[np.float64],
    ranges_m: NDArray[np.float64],
    lidar: LidarSpec,
    classifier: AlignmentClassifier,
) -> NDArray[np.float64]:
    """``(T,)`` scan-to-scan CorAl's P(aligned) (the baseline monitor: each scan at its
    estimate against the previous one at its own) on the ``checked`` steps, NaN elsewhere:
    what a ``coral_classifier`` gives on those steps, without scoring every step."""
    angles = lidar.angles()
    p = np.full(len(pose_est), math.nan)
    steps = np.flatnonzero(checked)
    for k in steps[steps > 0]:
        monitor = CoralMonitor(classifier, CORAL_FLAG, lidar=lidar)
        monitor.update(Scan(ranges_m[k - 1], angles), pose_est[k - 1])
        p[k] = monitor.update(Scan(ranges_m[k], angles), pose_est[k]).p_aligned
    return p


def scan_to_scan_checks(
    result: RunResult,
    ranges_m: NDArray[np.float64],
    lidar: LidarSpec,
    classifier: AlignmentClassifier,
) -> RunResult:
    """The run with :func:`scan_to_scan_p` on the steps the monitor checked as its
    ``coral_p_aligned``."""
    checked = np.all(np.isfinite(result.monitor), axis=1)
    p = scan_to_scan_p(checked, result.pose_est, ranges_m, lidar, classifier)
    return dataclasses.replace(result, coral_p_aligned=frozen_array(p))


@dataclass(frozen=True)
class MonitorScore:
    """How well one monitor component (or their combination) tells an error level.

    Args:
        component: One of :data:`~testbed.localisation.introspection.FEATURES` (a
            component or its moving average), ``combined`` (the combiner, scored
            leave-one-seed-out: each run by a combiner fitted on the other runs) or
            ``scan_to_scan`` (CorAl between consecutive scans, ``1 - p_aligned``, when
            the runs had a ``coral_classifier``).
        error_m: The event is "error above this" (m).
        auroc: ROC-AUC of the component's badness for the event, over the checked steps
            of all runs.
        flag_rate_good: Share of the checked steps with an error below
            :data:`GOOD_ERROR_M` that the component flags (``combined``: risk above the
            monitor's threshold; ``coral_map`` and ``scan_to_scan``: P(aligned) below
            0.5); NaN for a component without a flag of its own.
        steps: Checked steps scored.
    """

    component: str
    error_m: float
    auroc: float
    flag_rate_good: float
    steps: int


def monitor_scores(
    runs: Sequence[StudyRun], errors_m: Sequence[float] = MONITOR_ERRORS_M, threshold: float = 0.5
) -> tuple[list[MonitorScore], Combiner | None]:
    """ROC-AUC of every monitor component, the combination and scan-to-scan CorAl.

    Returns:
        The scores, and the combiner fitted on all runs for the first error level (what
        a later run's ``monitor.combiner`` loads); ``None`` when the runs had no monitor
        or one class is missing.
    """
    return score_monitor(
        [(r.seed, r.result.monitor, r.result.error_m, r.result.coral_p_aligned) for r in runs],
        errors_m,
        threshold,
    )


def score_monitor(
    series: Sequence[tuple[int, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]],
    errors_m: Sequence[float] = MONITOR_ERRORS_M,
    threshold: float = 0.5,
) -> tuple[list[MonitorScore], Combiner | None]:
    """:func:`monitor_scores` of plain series: per run ``(seed, monitor (T, 4), error_m
    (T,), scan-to-scan p_aligned (T,))``."""
    from quality.granger import auroc

    parts = []
    for seed_k, monitor, error, coral_p in series:
        checked = np.all(np.isfinite(monitor), axis=1)
        if checked.any():
            s2s = 1.0 - coral_p[checked]
            parts.append((seed_k, monitor_features(monitor[checked]), error[checked], s2s))
    if not parts:
        return [], None
    seed = np.concatenate([np.full(len(p[2]), p[0]) for p in parts])
    comps = np.concatenate([p[1] for p in parts])
    err = np.concatenate([p[2] for p in parts])
    s2s = np.concatenate([p[3] for p in parts])
    good = err < GOOD_ERROR_M
    scores = []
    combiner = None
    for level in errors_m:
        event = err > level
        for i, name in enumerate(FEATURES):
            flag = (
                float(np.mean(comps[good, 0] > threshold))
                if name == "coral_map" and good.any()
                else math.nan
            )
            scores.append(MonitorScore(name, level, auroc(event, comps[:, i]), flag, len(err)))
        risk = _held_out_risk(comps, err, seed, level)
        if risk is not None:
            flag = float(np.mean(risk[good] > threshold)) if good.any() else math.nan
            scores.append(MonitorScore("combined", level, auroc(event, risk), flag, len(err)))
        if np.isfinite(s2s).any():
            ok = np.isfinite(s2s)
            flag = (
                float(np.mean(s2s[good & ok] > 1.0 - CORAL_FLAG)) if (good & ok).any() else math.nan
            )
            scores.append(
                MonitorScore("scan_to_scan", level, auroc(event[ok], s2s[ok]), flag, int(ok.sum()))
            )
        if combiner is None:
            try:
                combiner = fit_combiner(comps, err, level)
            except InputError:
                combiner = None
    return scores, combiner


def _held_out_risk(
    comps: NDArray[np.float64], err: NDArray[np.float64], seed: NDArray[np.int64], level: float
) -> NDArray[np.float64] | None:
    """Each run's risk from a combiner fitted on the other runs (``None`` for one run)."""
    seeds = np.unique(seed)
    if len(seeds) < 2:
        return None
    risk = np.full(len(err), math.nan)
    for s in seeds:
        held = seed == s
        try:
            risk[held] = fit_combiner(comps[~held], err[~held], level).risk(comps[held])
        except InputError:
            return None
    return risk


def write_monitor_scores(
    scores: Sequence[MonitorScore], combiner: Combiner | None, out: Path
) -> dict[str, Path]:
    """``monitor.csv`` (one row per score) and ``monitor-combiner.json`` under ``out``,
    when there is something to write."""
    paths = {}
    if scores:
        paths["monitor"] = out / "monitor.csv"
        with paths["monitor"].open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["component", "error_m", "auroc", "flag_rate_good", "steps"])
            writer.writerows(
                [m.component, m.error_m, m.auroc, m.flag_rate_good, m.steps] for m in scores
            )
    if combiner is not None:
        paths["combiner"] = combiner.save(out / "monitor-combiner.json")
    return paths
