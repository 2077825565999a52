"""Self-supervised alignment classifier: P(aligned) from a scorer's features.

Labels come free from scan pairs whose poses are already aligned (ground truth in
simulation, the SLAM-corrected poses of a log): each pair is scored once at its aligned
poses (label 1) and at poses whose source scan is perturbed in its own sensor frame by
known translations and small yaw errors (label 0). A balanced logistic regression on the
scorer's features (CorAl: ``[joint, separate, overlap]``) learns its own boundary, as the
authors' classifier does (``shared/research/coral.md`` section 4).

The fitted model is a handful of numbers (feature standardisation, weights, bias) saved
as a small JSON file; prediction is plain numpy, no scikit-learn needed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, ValidationInfo, field_validator

from quality.coral.scorers import SCORERS, Scorer
from worlds.config import Count, PositiveFloat, Real, stage
from worlds.errors import InputError
from worlds.lidar import Scan
from worlds.records import write_json
from worlds.se2 import as_poses, compose, transform_points

# Below this total |offset| a perturbation counts as aligned (the authors' rule).
ALIGNED_TOLERANCE = 1e-4
# Version of the saved classifier file.
FILE_FORMAT = 1

# Progress callback: ``progress(done, total)`` after each scan pair.
Progress = Callable[[int, int], None]

T = TypeVar("T")
# A tuple of at least one value.
NonEmpty = Annotated[tuple[T, ...], Field(min_length=1)]


@stage("perturbations")
class Perturbations:
    """The misalignments the classifier is trained to detect.

    The defaults are the grid of ``shared/research/coral.md`` section 6 (|t| from 0.05 to
    0.5 m in 4 directions, yaw 0, 0.5 or 1.7 degrees). Each pair gets ``per_pair`` offsets
    drawn from the grid magnitude x direction x yaw:
    ``directions`` evenly spaced headings (turned by a random phase per pair, so all
    headings are covered over many pairs) and yaw errors of random sign. A grid cell is
    drawn with probability proportional to its magnitude's weight. The default weights
    (3, 2, 1, 1, 1) draw the hard 5 and 10 cm errors more often, so the classifier's
    boundary is set by them rather than by the easy large errors; they were chosen by
    2-fold cross-validation on the Intel lab's pairs (equal, (2, 2, 1, 1, 1) and these;
    mean balanced accuracy at 0.05 to 0.3 m over CorAl, point-to-point and point-to-line,
    consecutive and distant pairs: 85.4, 86.4 and 86.7 %), not on the test buildings.

    Args:
        magnitudes_m: Translation error magnitudes (m).
        directions: Number of evenly spaced translation directions.
        yaws_rad: Yaw error magnitudes (rad), combined with every translation.
        per_pair: Misaligned samples per pair (drawn without replacement from the grid).
        magnitude_weights: Positive draw weight of each magnitude; ``None`` is equal
            weights.
    """

    magnitudes_m: NonEmpty[PositiveFloat] = (0.05, 0.1, 0.2, 0.3, 0.5)
    directions: Count = 4
    yaws_rad: tuple[Real, ...] = (0.0, math.radians(0.5), math.radians(1.7))
    per_pair: Count = 8
    magnitude_weights: tuple[PositiveFloat, ...] | None = (3.0, 2.0, 1.0, 1.0, 1.0)

    @field_validator("per_pair")
    @classmethod
    def _within_the_grid(cls, value: int, info: ValidationInfo) -> int:
        data = info.data
        if {"magnitudes_m", "directions", "yaws_rad"} <= data.keys():
            grid = len(data["magnitudes_m"]) * data["directions"] * len(data["yaws_rad"])
            if value > grid:
                raise ValueError(f"must be at most {grid} (the grid size)")
        return value

    @field_validator("magnitude_weights")
    @classmethod
    def _one_per_magnitude(
        cls, value: tuple[float, ...] | None, info: ValidationInfo
    ) -> tuple[float, ...] | None:
        magnitudes = info.data.get("magnitudes_m")
        if value is not None and magnitudes is not None and len(value) != len(magnitudes):
            raise ValueError(f"need one positive weight per magnitude ({len(magnitudes)})")
        return value

    def offsets(self, rng: np.random.Generator) -> NDArray[np.float64]:
        """``(per_pair, 3)`` sensor-frame offsets ``(dx_m, dy_m, dyaw_rad)`` for one pair."""
        mag, heading, yaw = np.meshgrid(
            np.asarray(self.magnitudes_m),
            2.0 * np.pi * np.arange(self.directions) / self.directions,
            np.asarray(self.yaws_rad),
            indexing="ij",
        )
        # The grid is raveled magnitude-major: each magnitude's cells are contiguous.
        weight = np.repeat(
            np.asarray(self.magnitude_weights or np.ones(len(self.magnitudes_m)), dtype=float),
            self.directions * len(self.yaws_rad),
        )
        pick = rng.choice(mag.size, size=self.per_pair, replace=False, p=weight / weight.sum())
        heading = heading.ravel()[pick] + rng.uniform(0.0, 2.0 * np.pi)
        sign = rng.choice([-1.0, 1.0], size=self.per_pair)
        m = mag.ravel()[pick]
        return np.stack([m * np.cos(heading), m * np.sin(heading), sign * yaw.ravel()[pick]], -1)


def pair_features(
    scorer: Scorer, scan_a: Scan, pose_a: ArrayLike, scan_b: Scan, poses_b: ArrayLike
) -> NDArray[np.float64]:
    """A scorer's features of scan ``a`` against scan ``b`` at one or many poses of ``b``.

    Args:
        scorer: The score (``quality.coral.scorers``).
        scan_a: Reference scan; its sensor-frame points are placed at ``pose_a``.
        pose_a: ``(3,)`` world pose of ``scan_a``.
        scan_b: Source scan.
        poses_b: ``(3,)`` or ``(M, 3)`` world poses of ``scan_b`` to score.

    Returns:
        ``(M, F)`` features (``(F,)`` for one pose); NaN rows where the pair cannot be
        scored (no overlap).
    """
    pb = as_poses(poses_b)
    world_a = transform_points(as_poses(pose_a), scan_a.points())
    local_b = scan_b.points()
    rows = np.array(
        [scorer.features(world_a, transform_points(p, local_b)) for p in pb.reshape(-1, 3)]
    )
    return rows[0] if pb.ndim == 1 else rows


def training_set(
    pairs: Sequence[tuple[Scan, Scan]],
    scorer: Scorer,
    perturbations: Perturbations,
    rng: np.random.Generator,
    progress: Progress | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Self-supervised training examples from aligned scan pairs.

    Args:
        pairs: ``(reference, source)`` scans whose ``pose_world`` are aligned.
        scorer: The score to compute.
        perturbations: Misalignments applied to the source in its sensor frame.
        rng: Draws the perturbations.
        progress: Called as ``progress(done, total)`` after each pair.

    Returns:
        Features ``(M, F)`` and labels ``(M,)`` (1 aligned, 0 misaligned), one aligned
        and ``perturbations.per_pair`` misaligned rows per pair; rows that cannot be
        scored are dropped.
    """
    xs, ys = [], []
    for k, (a, b) in enumerate(pairs):
        offsets = np.concatenate([np.zeros((1, 3)), perturbations.offsets(rng)])
        xs.append(pair_features(scorer, a, a.pose_world, b, compose(b.pose_world, offsets)))
        ys.append((np.abs(offsets).sum(axis=1) < ALIGNED_TOLERANCE).astype(np.int64))
        if progress is not None:
            progress(k + 1, len(pairs))
    if not xs:
        raise InputError("no scan pairs to train on", field="train")
    x, y = np.concatenate(xs), np.concatenate(ys)
    ok = np.all(np.isfinite(x), axis=1)
    return x[ok], y[ok]


@dataclass(frozen=True, eq=False)
class AlignmentClassifier:
    """Balanced logistic regression on a scorer's standardised features.

    ``P(aligned | x) = sigmoid(w . (x - mean) / scale + b)``; a pair the scorer cannot
    score (NaN features, e.g. no overlap) gets P = 0.

    Args:
        scorer: The scorer whose features the model reads.
        mean: ``(F,)`` feature means of the training set.
        scale: ``(F,)`` feature standard deviations of the training set.
        weights: ``(F,)`` logistic weights on the standardised features.
        bias: Logistic intercept.
        n_train: Training examples (aligned, misaligned).
    """

    scorer: Scorer
    mean: NDArray[np.float64]
    scale: NDArray[np.float64]
    weights: NDArray[np.float64]
    bias: float
    n_train: tuple[int, int]

    def p_aligned_features(self, features: ArrayLike) -> NDArray[np.float64]:
        """``(M,)`` P(aligned) for ``(M, F)`` feature rows (0 for rows with NaN)."""
        x = np.atleast_2d(np.asarray(features, dtype=float))
        z = ((x - self.mean) / self.scale) @ self.weights + self.bias
        p = 0.5 * (1.0 + np.tanh(0.5 * z))  # the logistic function, without overflow
        return np.where(np.all(np.isfinite(x), axis=1), p, 0.0)

    def p_aligned(self, scan_a: Scan, pose_a: ArrayLike, scan_b: Scan, pose_b: ArrayLike) -> float:
        """P(scan ``a`` at ``pose_a`` and scan ``b`` at ``pose_b`` are aligned).

        Args:
            scan_a: Reference scan (its sensor-frame points are used, not its pose).
            pose_a: ``(3,)`` world pose to place ``scan_a`` at.
            scan_b: Source scan.
            pose_b: ``(3,)`` world pose to place ``scan_b`` at.
        """
        return float(
            self.p_aligned_features(pair_features(self.scorer, scan_a, pose_a, scan_b, pose_b))[0]
        )

    def to_dict(self) -> dict[str, Any]:
        """The model as plain JSON types."""
        return {
            "format": FILE_FORMAT,
            "scorer": self.scorer.name,
            "scorer_params": asdict(self.scorer),
            "feature_names": list(self.scorer.feature_names),
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "weights": self.weights.tolist(),
            "bias": self.bias,
            "n_train": list(self.n_train),
        }

    def save(self, path: str | Path) -> Path:
        """Write the model as JSON (a few hundred bytes); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        return write_json(path, self.to_dict())


def load_classifier(path: str | Path) -> AlignmentClassifier:
    """Read a model written by :meth:`AlignmentClassifier.save`.

    Raises:
        InputError: Missing file, malformed JSON, unknown scorer or wrong field shapes.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", source=path, hint="train one with testbed coral-eval")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"malformed JSON ({exc})", source=path) from None
    if not isinstance(doc, dict) or doc.get("format") != FILE_FORMAT:
        raise InputError(
            f"not a format-{FILE_FORMAT} alignment classifier", source=path, field="format"
        )
    name = doc.get("scorer")
    if name not in SCORERS:
        raise InputError(
            f"unknown scorer {name!r}", source=path, field="scorer", hint=f"known: {list(SCORERS)}"
        )
    try:
        scorer = SCORERS[name](**doc["scorer_params"])
        arrays = {k: np.asarray(doc[k], dtype=float) for k in ("mean", "scale", "weights")}
        bias = float(doc["bias"])
        n_train = tuple(int(v) for v in doc["n_train"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"missing or malformed field ({exc})", source=path) from None
    n_features = len(scorer.feature_names)
    for key, arr in arrays.items():
        if arr.shape != (n_features,):
            raise InputError(
                f"need {n_features} values, got shape {arr.shape}", source=path, field=key
            )
    return AlignmentClassifier(
        scorer, arrays["mean"], arrays["scale"], arrays["weights"], bias, (n_train[0], n_train[1])
    )


def fit_classifier(
    scorer: Scorer, features: ArrayLike, labels: ArrayLike, regularisation: float = 1.0
) -> AlignmentClassifier:
    """Fit the balanced logistic regression on standardised features.

    Args:
        scorer: The scorer that produced the features (kept with the model).
        features: ``(M, F)`` finite training features.
        labels: ``(M,)`` 1 aligned, 0 misaligned; both classes must be present.
        regularisation: Inverse L2 strength ``C`` of scikit-learn's LogisticRegression.
    """
    from sklearn.linear_model import LogisticRegression  # heavy: only when training

    x = np.asarray(features, dtype=float)
    y = np.asarray(labels).astype(np.int64)
    n_pos, n_neg = int(np.count_nonzero(y == 1)), int(np.count_nonzero(y == 0))
    if n_pos == 0 or n_neg == 0:
        raise InputError(
            f"need aligned and misaligned examples, got {n_pos} and {n_neg}",
            field="train",
            hint="train on more scan pairs that overlap",
        )
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale = np.where(scale > 0.0, scale, 1.0)
    model = LogisticRegression(class_weight="balanced", C=regularisation)
    model.fit((x - mean) / scale, y)
    return AlignmentClassifier(
        scorer=scorer,
        mean=mean,
        scale=scale,
        weights=model.coef_[0].astype(float),
        bias=float(model.intercept_[0]),
        n_train=(n_pos, n_neg),
    )
