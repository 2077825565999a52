"""Online introspection for the closed loop: CorAl between consecutive scans at the estimates.

Each control step, the newest scan placed at the localiser's estimate is compared with the
previous scan placed at its estimate. If the two estimates are consistent with what the
scans see, the clouds overlap cleanly and P(aligned) is high; a jump or drift in the
estimate between steps smears the joint cloud and the step is flagged.

Typical use in the drive loop (one call per step, after the filter update)::

    monitor = CoralMonitor(load_classifier("classifier-coral-consecutive.json"))
    check = monitor.update(scan, estimate)   # CoralCheck; NaN on the first scan
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quality.coral.classifier import AlignmentClassifier
from quality.coral.entropy import Coral
from worlds.errors import InputError
from worlds.lidar import LidarSpec, Scan
from worlds.se2 import as_poses, transform_points


@dataclass(frozen=True)
class CoralCheck:
    """CorAl of one step: this scan at its estimate against the previous one at its own.

    Args:
        p_aligned: P(aligned) from the classifier; NaN on the first scan (nothing to
            compare with); 0 when the scans do not overlap.
        flagged: ``p_aligned < threshold`` (never on the first scan).
        joint: Mean joint entropy at the scorer's ``radius_m`` (nats); NaN when not scored.
        separate: Mean separate entropy at ``radius_m`` (nats); NaN when not scored.
        overlap: Fraction of points in the overlap at ``radius_m``; NaN on the first scan.
    """

    p_aligned: float
    flagged: bool
    joint: float
    separate: float
    overlap: float


# The record of a step without a previous scan.
FIRST_CHECK = CoralCheck(math.nan, False, math.nan, math.nan, math.nan)


class CoralMonitor:
    """Scores each new scan against an earlier one at the localiser's estimates.

    Args:
        classifier: A classifier trained on CorAl features (``scorer`` a :class:`Coral`),
            ideally on pairs spaced like the run's scans ``lag`` steps apart.
        threshold: Steps with ``p_aligned`` below this are flagged.
        lag: Compare with the scan this many updates back (1: the previous one). A
            longer lag sees the estimate's drift accumulated over ``lag`` steps.
        lidar: The lidar whose scans are scored: its ``mount`` places the end points on
            the robot (``None``: the lidar sits at the robot's centre).
    """

    def __init__(
        self,
        classifier: AlignmentClassifier,
        threshold: float = 0.5,
        lag: int = 1,
        lidar: LidarSpec | None = None,
    ) -> None:
        if not isinstance(classifier.scorer, Coral):
            raise InputError(
                f"the monitor needs a CorAl classifier, got {classifier.scorer.name!r}",
                field="coral.classifier",
                hint="use classifier-coral-consecutive.json from testbed coral-eval",
            )
        if not 0.0 < threshold < 1.0:
            raise InputError(f"must be in (0, 1), got {threshold!r}", field="coral.threshold")
        if lag < 1:
            raise InputError(f"must be at least 1, got {lag!r}", field="coral.lag")
        self._classifier = classifier
        self._scorer: Coral = classifier.scorer
        self._threshold = threshold
        self._history: deque[NDArray[np.float64]] = deque(maxlen=lag + 1)
        self._lidar = lidar

    def reset(self) -> None:
        """Forget the earlier scans (start of a new run)."""
        self._history.clear()

    def update(self, scan: Scan, pose_est: ArrayLike) -> CoralCheck:
        """Score ``scan`` at ``pose_est`` against the scan ``lag`` updates back at its
        estimate (early in a run, the oldest one seen).

        Args:
            scan: The newest scan (its sensor-frame points, through the lidar's mount,
                are used, not its pose).
            pose_est: ``(3,)`` the localiser's estimate of the pose ``scan`` was taken at
                (map frame).

        Returns:
            This step's check; :data:`FIRST_CHECK` for the first scan.
        """
        try:
            pose = as_poses(pose_est).reshape(3)
        except ValueError as exc:
            raise InputError(str(exc), field="pose_est") from None
        points = scan.points() if self._lidar is None else self._lidar.to_base(scan.points())
        current = transform_points(pose, points)
        self._history.append(current)
        if len(self._history) < 2:
            return FIRST_CHECK
        previous = self._history[0]
        result, wide = self._scorer.scores(previous, current)
        p = float(self._classifier.p_aligned_features(Coral.features_of(result, wide))[0])
        return CoralCheck(
            p_aligned=p,
            flagged=p < self._threshold,
            joint=result.joint,
            separate=result.separate,
            overlap=result.overlap,
        )
