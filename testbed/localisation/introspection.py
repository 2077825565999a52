"""Introspection that detects and predicts localisation trouble, online, from the estimate.

Scan-to-scan CorAl (:mod:`~testbed.localisation.coral_monitor`) sees jumps of the
estimate but not a steady offset: both scans move with it. :class:`IntrospectionMonitor`
compares the scan with the *map* instead, and adds what predicts drift that no single
scan can see (inside a featureless aisle a scan at the wrong place along the aisle
matches the map as well as one at the right place). Per step, at the estimate:

- ``coral_map`` (detection): ``1 - P(aligned)`` of CorAl between the current scan placed
  at the estimate and the expected scan ray-cast at the estimate on the map; the
  classifier is trained self-supervised on the map itself (:func:`train_map_classifier`:
  expected scans at random free poses against noisy copies, aligned and perturbed, as
  ``testbed coral-eval`` does for scan pairs);
- ``likelihood`` (detection): minus the mean per-beam log-likelihood of the scan at the
  estimate under the localiser's sensor model;
- ``alignability`` (prediction): ``-log`` of Nobili's alpha of the alignability layers
  at the estimate (floored at one beam's share): high in an aisle;
- ``covariance`` (prediction): ``log`` of the filter's worst-direction position std (m).

Each component is a badness (higher is worse). Errors persist (a filter that has locked
onto a look-alike place stays there), so the monitor also keeps each component's
exponential moving average over its last :data:`MEMORY_CHECKS` checks
(:func:`monitor_features`). :class:`Combiner` is a balanced logistic regression from the
four components and their averages to P(error > ``failure_m``), fitted on logged runs,
whose true error the simulator knows (:func:`fit_combiner`); the monitor flags a step
when that probability exceeds ``threshold`` (or, without a combiner, when scan-to-map
CorAl says misaligned).

Frames: map (world) frame; metres, radians.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quality.alignability.layers import AlignabilityMap
from quality.coral.classifier import (
    AlignmentClassifier,
    Perturbations,
    fit_classifier,
    training_set,
)
from quality.coral.entropy import Coral
from worlds.config import Count, Flag, NonNegativeInt, Probability, stage
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec, Scan
from worlds.raycast import RayCaster, raycast
from worlds.se2 import compose

# The components, in the order of the combiner's features.
COMPONENTS = ("coral_map", "likelihood", "alignability", "covariance")
# The combiner's features: the components and their moving averages.
FEATURES = COMPONENTS + tuple(f"{c}_average" for c in COMPONENTS)
# Time constant of the moving averages, in monitor checks.
MEMORY_CHECKS = 10
# Free poses for the self-supervised training keep this far from obstacles (m).
TRAIN_CLEARANCE_M = 0.3
# Std (x_m, y_m, yaw_rad) of the error of the aligned training examples: a filter that
# tracks is off by a few centimetres; scan-to-map CorAl should not flag that.
ALIGNED_JITTER = (0.03, 0.03, 0.01)
# The misalignments scan-to-map CorAl is trained to flag: the monitor is about errors of
# a tenth of a metre and more, not the 5 cm pair errors of testbed coral-eval.
MAP_PERTURBATIONS = Perturbations(
    magnitudes_m=(0.15, 0.3, 0.5, 1.0), magnitude_weights=(2.0, 1.0, 1.0, 1.0)
)
# Floor of the position std before its log (m).
MIN_STD_M = 1e-4

LogLikelihood = Callable[[NDArray[np.float64], Scan], NDArray[np.float64]]


@stage("monitor")
class MonitorConfig:
    """The introspection monitor in the closed loop.

    Args:
        enabled: Compute the monitor every step (logged; the mitigation acts on its flag).
        combiner: A combiner JSON (:meth:`Combiner.save`; the alignability study writes
            ``monitor-combiner.json``); ``None`` flags on scan-to-map CorAl alone.
        threshold: A step is flagged when P(error > failure) (or, without a combiner,
            ``1 - P(aligned)``) exceeds this.
        period_steps: Check every this many control steps (one CorAl scoring costs a few
            ms); the flag holds in between.
        train_poses: Free poses of the self-supervised scan-to-map classifier's training.
        train_seed: Seeds that training (the map and the lidar fix everything else).
    """

    enabled: Flag = False
    combiner: str | None = None
    threshold: Probability = 0.5
    period_steps: Count = 5
    train_poses: Count = 150
    train_seed: NonNegativeInt = 0


@dataclass(frozen=True)
class MonitorCheck:
    """One step's monitor output.

    Args:
        components: ``(4,)`` badness per :data:`COMPONENTS`.
        risk: The score the flag thresholds: the combiner's P(error > failure), or
            without a combiner scan-to-map CorAl's ``1 - P(aligned)``.
        flagged: The step is flagged.
    """

    components: NDArray[np.float64]
    risk: float
    flagged: bool

    @property
    def alpha(self) -> float:
        """Nobili's alpha at the estimate (floored at one beam's share), from the
        ``alignability`` component."""
        return math.exp(-float(self.components[2]))


@dataclass(frozen=True, eq=False)
class Combiner:
    """Balanced logistic regression from the features to P(error > ``failure_m``).

    Args:
        mean, scale: ``(8,)`` standardisation of the :data:`FEATURES`.
        weights: ``(8,)`` coefficients on the standardised features.
        bias: Intercept.
        failure_m: The error the probability is about (m).
    """

    mean: NDArray[np.float64]
    scale: NDArray[np.float64]
    weights: NDArray[np.float64]
    bias: float
    failure_m: float

    def risk(self, features: ArrayLike) -> NDArray[np.float64]:
        """``(N,)`` P(error > failure) for ``(N, 8)`` features (NaN rows stay NaN)."""
        x = (np.asarray(features, dtype=float) - self.mean) / self.scale
        return 1.0 / (1.0 + np.exp(-(x @ self.weights + self.bias)))

    def save(self, path: str | Path) -> Path:
        out = Path(path)
        out.write_text(
            json.dumps(
                {
                    "components": list(FEATURES),
                    "mean": self.mean.tolist(),
                    "scale": self.scale.tolist(),
                    "weights": self.weights.tolist(),
                    "bias": self.bias,
                    "failure_m": self.failure_m,
                },
                indent=1,
            )
        )
        return out


def monitor_features(
    components: ArrayLike, memory_checks: int = MEMORY_CHECKS
) -> NDArray[np.float64]:
    """The combiner's features of consecutive checks: components and moving averages.

    Args:
        components: ``(N, 4)`` the components of one run's checks, in order.
        memory_checks: Time constant of ``e_k = e_{k-1} + (c_k - e_{k-1}) / memory``,
            started at ``e_0 = c_0``.

    Returns:
        ``(N, 8)`` per :data:`FEATURES`.
    """
    from scipy.signal import lfilter

    c = np.asarray(components, dtype=float).reshape(-1, len(COMPONENTS))
    if len(c) == 0:
        return np.zeros((0, len(FEATURES)))
    a = 1.0 / memory_checks
    avg, _ = lfilter([a], [1.0, a - 1.0], c, axis=0, zi=(1.0 - a) * c[:1])
    return np.hstack([c, avg])


def load_combiner(path: str | Path) -> Combiner:
    """Read :meth:`Combiner.save`'s file.

    Raises:
        InputError: A missing or malformed file (field ``monitor.combiner``).
    """
    try:
        data = json.loads(Path(path).read_text())
        if list(data["components"]) != list(FEATURES):
            raise ValueError(f"components {data['components']} are not {list(FEATURES)}")
        arrays = [
            np.asarray(data[k], dtype=float).reshape(len(FEATURES))
            for k in ("mean", "scale", "weights")
        ]
        return Combiner(*arrays, float(data["bias"]), float(data["failure_m"]))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(
            f"cannot read the combiner: {exc}",
            source=str(path),
            field="monitor.combiner",
            hint="use monitor-combiner.json from testbed alignability-vs-error --monitor",
        ) from None


def fit_combiner(
    features: ArrayLike, error_m: ArrayLike, failure_m: float, regularisation: float = 1.0
) -> Combiner:
    """Fit the combiner on logged steps whose true error is known.

    Args:
        features: ``(N, 8)`` :func:`monitor_features` per step (rows with NaN skipped).
        error_m: ``(N,)`` true position error per step (m).
        failure_m: Steps above this error are the positive class (m).
        regularisation: Inverse L2 strength ``C`` of the logistic regression.

    Raises:
        InputError: Only one class among the usable steps.
    """
    from sklearn.linear_model import LogisticRegression  # heavy: only when training

    x = np.asarray(features, dtype=float)
    y = np.asarray(error_m, dtype=float) > failure_m
    ok = np.all(np.isfinite(x), axis=1)
    x, y = x[ok], y[ok]
    if y.all() or not y.any():
        raise InputError(
            f"need steps with and without an error above {failure_m} m, got {int(y.sum())} "
            f"of {len(y)}",
            field="monitor",
            hint="train on runs where the robot sometimes gets lost",
        )
    mean = x.mean(axis=0)
    scale = np.where(x.std(axis=0) > 0.0, x.std(axis=0), 1.0)
    model = LogisticRegression(class_weight="balanced", C=regularisation)
    model.fit((x - mean) / scale, y)
    return Combiner(
        mean, scale, model.coef_[0].astype(float), float(model.intercept_[0]), failure_m
    )


def free_poses(
    grid: OccupancyGrid, n: int, clearance_m: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """``(n, 3)`` poses at free cell centres at least ``clearance_m`` from obstacles,
    uniform yaw (world frame)."""
    ok = np.flatnonzero((grid.free & (grid.distance_field >= clearance_m)).reshape(-1))
    if len(ok) == 0:
        raise InputError(f"no free cell {clearance_m} m from an obstacle", field="grid")
    iy, ix = np.divmod(ok[rng.integers(len(ok), size=n)], grid.shape[1])
    xy = grid.cell_to_world(np.column_stack([ix, iy]))
    return np.column_stack([xy, rng.uniform(-math.pi, math.pi, n)])


def train_map_classifier(
    grid: OccupancyGrid,
    lidar: LidarSpec,
    n_poses: int,
    rng: np.random.Generator,
    perturbations: Perturbations | None = None,
) -> AlignmentClassifier:
    """Scan-to-map CorAl's classifier, trained self-supervised on the map.

    At random free poses the expected scan (ray cast on the map) is the reference; the
    source is a noisy scan (the lidar's noise) ray cast :data:`ALIGNED_JITTER` away, the
    error of a localiser that tracks, placed at the reference's pose. It is the aligned
    example; its copies perturbed by :data:`MAP_PERTURBATIONS` (or ``perturbations``) in
    the sensor frame, as ``testbed coral-eval`` does, are the misaligned ones.
    """
    poses = free_poses(grid, n_poses, TRAIN_CLEARANCE_M, rng)
    jitter = rng.normal(0.0, 1.0, poses.shape) * np.asarray(ALIGNED_JITTER)
    exact = raycast(grid, poses, lidar)
    noisy = lidar.corrupt(raycast(grid, poses + jitter, lidar), rng)
    angles = lidar.angles()
    pairs = [
        (Scan(e, angles, p), Scan(z, angles, p))
        for e, z, p in zip(exact, noisy, poses, strict=True)
    ]
    scorer = Coral()
    x, y = training_set(pairs, scorer, perturbations or MAP_PERTURBATIONS, rng)
    return fit_classifier(scorer, x, y)


def worst_std_m(cov: NDArray[np.float64]) -> float:
    """The worst-direction position std of a ``(3, 3)`` covariance (m)."""
    a, b, d = float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])
    return math.sqrt(max(0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b), 0.0))


class IntrospectionMonitor:
    """The four components and the flag, one :meth:`update` per step.

    Args:
        grid: The robot's map.
        lidar: The lidar (the expected scans use its beams and range).
        classifier: Scan-to-map CorAl's classifier (:func:`train_map_classifier`).
        layers: The alignability layers of the map for this lidar.
        log_likelihood: ``log_likelihood(poses (N, 3), scan) -> (N,)`` of the localiser's
            sensor model (:meth:`MonteCarloLocalizer.log_likelihoods`).
        combiner: Turns the components into a risk; ``None`` flags on CorAl alone.
        threshold: The flag's threshold.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        lidar: LidarSpec,
        classifier: AlignmentClassifier,
        layers: AlignabilityMap,
        log_likelihood: LogLikelihood,
        combiner: Combiner | None = None,
        threshold: float = 0.5,
    ) -> None:
        self.grid = grid
        self.lidar = lidar
        self.classifier = classifier
        self.layers = layers
        self.log_likelihood = log_likelihood
        self.combiner = combiner
        self.threshold = threshold
        self._scorer: Coral = classifier.scorer  # type: ignore[assignment]
        self._angles = lidar.angles()
        self._caster = RayCaster(grid, lidar)
        self._average: NDArray[np.float64] | None = None

    def reset(self) -> None:
        """Forget the moving averages (a new run)."""
        self._average = None

    def components(self, scan: Scan, estimate: ArrayLike, cov: ArrayLike) -> NDArray[np.float64]:
        """``(4,)`` badness per :data:`COMPONENTS` of ``scan`` at ``estimate``."""
        pose = np.asarray(estimate, dtype=float).reshape(3)
        x, y, yaw = (float(v) for v in self._sensor_pose(pose))
        expected = Scan(self._caster.cast_one(x, y, yaw), self._angles).points()
        seen = scan.points()
        if len(seen) and len(expected):
            # The expected scan is cast from where the lidar sits at the estimate, and
            # CorAl's entropies do not change under a rigid motion of both clouds: score
            # them in the sensor frame.
            small, wide = self._scorer.scores(expected, seen)
            p = float(self.classifier.p_aligned_features(Coral.features_of(small, wide))[0])
        else:
            p = 0.0
        beams = max(1, len(seen))
        loglik = float(self.log_likelihood(pose[None], scan)[0]) / beams
        alpha = float(self.layers.value_at("alpha_nobili", pose[None, :2])[0])
        floor = 1.0 / self.lidar.beams
        std = worst_std_m(np.asarray(cov, dtype=float))
        return np.array(
            [1.0 - p, -loglik, -math.log(max(alpha, floor)), math.log(max(std, MIN_STD_M))]
        )

    def _sensor_pose(self, pose: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(3,)`` the lidar's pose for a robot pose (the same pose when not mounted)."""
        if not self.lidar.mounted:
            return pose
        return compose(pose, np.asarray(self.lidar.mount, dtype=float)).reshape(3)

    def update(self, scan: Scan, estimate: ArrayLike, cov: ArrayLike) -> MonitorCheck:
        """This step's components, risk and flag."""
        c = self.components(scan, estimate, cov)
        a = 1.0 / MEMORY_CHECKS
        self._average = (
            c.copy() if self._average is None else self._average + a * (c - self._average)
        )
        if self.combiner is None:
            return MonitorCheck(c, float(c[0]), bool(c[0] > self.threshold))
        risk = float(self.combiner.risk(np.concatenate([c, self._average])[None])[0])
        return MonitorCheck(c, risk, risk > self.threshold)
