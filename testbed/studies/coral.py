"""Accuracy of alignment classifiers against translation error, the CorAl papers' experiment.

Scan sets come from real CARMEN logs (corrected poses) or are simulated along a world's
route by ray casting. Classifiers (CorAl and the residual baselines) are trained
self-supervised on the *train* sets and tested on the *test* sets (train on one building,
test on another). For every test pair and every error magnitude ``e`` the source scan is
moved by ``e`` in a random direction of its sensor frame; the accuracy at ``e`` is that of
the balanced set of the aligned pairs and the pairs misaligned by ``e``::

    accuracy(e) = (aligned pairs called aligned + pairs at e called misaligned) / (2 n)

Pairs are ``consecutive`` (scan k and k + 1) or ``distant`` (scan k and the first later scan
at least ``distant_min_m`` away); both kinds keep only pairs whose scans see the same
structure at their true poses (``min_shared``), judged by the same rule for every method.

The logs' SLAM-corrected poses are not exact: a few percent of consecutive Freiburg 079
pairs are off by 5 to 10 cm and 1 to 2.6 degrees (CorAl calls them misaligned, and ICP
confirms it). By default every pair's source pose is therefore first refined by a
point-to-point ICP against its reference (``refine_gate_m``), and pairs that ICP moves
by more than ``refine_max_m`` / ``refine_max_rad`` are dropped.

The pair kinds, the ICP and the error offsets are the pure functions of
:mod:`quality.coral.scan_pairs`; the figures are in :mod:`testbed.figures.coral`.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, field_validator

from quality.coral.classifier import (
    AlignmentClassifier,
    Perturbations,
    fit_classifier,
    pair_features,
    training_set,
)
from quality.coral.entropy import Coral
from quality.coral.scan_pairs import (
    ERRORS_M,
    PAIR_KINDS,
    error_offsets,
    pair_indices,
    refine_pose,
    shared_fraction,
)
from quality.coral.scorers import NDTScore, PointToLine, PointToPoint, Scorer
from testbed.studies.records import AccuracyRow
from worlds.carmen import read_carmen
from worlds.catalog import resolve_world
from worlds.config import Count, NonNegativeFloat, NonNegativeInt, PositiveFloat, Probability, stage
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec, Scan
from worlds.raycast import raycast
from worlds.se2 import compose, relative, wrap_angle
from worlds.world import World

# File suffixes read as CARMEN logs; anything else is a world spec to simulate.
CARMEN_SUFFIXES = (".log", ".gz", ".clf")
ACCURACY_COLUMNS = (
    "method",
    "pair_kind",
    "error_m",
    "accuracy",
    "accuracy_aligned",
    "accuracy_misaligned",
    "n",
    "train",
    "test",
)

# Progress callback: ``progress(stage, done, total)`` after each scan pair of a stage.
Progress = Callable[[str, int, int], None]
# The scorers :class:`EvalConfig` evaluates, by name: CorAl and its baselines.
SCORER_NAMES = (Coral.name, PointToPoint.name, PointToLine.name, NDTScore.name)
# A pair kind of :data:`quality.coral.scan_pairs.PAIR_KINDS`.
PairKind = Literal["consecutive", "distant"]


@dataclass(frozen=True)
class ScanSet:
    """Scans of one place with aligned world poses (``Scan.pose_world`` set on each)."""

    name: str
    scans: tuple[Scan, ...]

    def poses(self) -> NDArray[np.float64]:
        """``(K, 3)`` world poses."""
        return np.array([s.pose_world for s in self.scans]).reshape(-1, 3)


@stage("coral_eval.sim")
class SimScans:
    """How scans are simulated along a world's route.

    Args:
        lidar: The simulated lidar (beams, range, noise).
        spacing_m: Distance between consecutive scans along the route (m).
        grid_resolution_m: Cell size of the ray-cast map (m).
        yaw_wobble_rad: Standard deviation of random heading noise about the route
            direction (rad): a driven robot never heads exactly along its route.
        route: The world route; ``None`` is its default.
    """

    lidar: LidarSpec = field(
        default_factory=lambda: LidarSpec(beams=360, max_range_m=12.0, range_noise_std_m=0.02)
    )
    spacing_m: PositiveFloat = 0.3
    grid_resolution_m: PositiveFloat = 0.02
    yaw_wobble_rad: NonNegativeFloat = 0.02
    route: str | None = None


def route_poses(waypoints: NDArray[np.float64], spacing_m: float) -> NDArray[np.float64]:
    """``(K, 3)`` poses every ``spacing_m`` along a waypoint polyline, heading along it.

    Args:
        waypoints: ``(W, 3)`` route waypoints (world frame; their yaw is not used).
        spacing_m: Arc length between samples (m).
    """
    xy = waypoints[:, :2]
    seg = np.diff(xy, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    keep = seg_len > 0.0
    seg, seg_len, start = seg[keep], seg_len[keep], xy[:-1][keep]
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s = np.arange(0.0, cum[-1], spacing_m)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - cum[k]) / seg_len[k]
    pos = start[k] + frac[:, None] * seg[k]
    return np.column_stack([pos, np.arctan2(seg[k, 1], seg[k, 0])])


def simulate_scans(world: World, sim: SimScans, rng: np.random.Generator) -> ScanSet:
    """Noisy ray-cast scans every ``sim.spacing_m`` along a world's route.

    Args:
        world: The world; its rasterised map is ray cast.
        sim: Lidar, spacing, map resolution and route.
        rng: Draws the heading wobble and the range noise.
    """
    grid = OccupancyGrid.from_world(world, sim.grid_resolution_m)
    poses = route_poses(world.route_poses(sim.route), sim.spacing_m)
    poses[:, 2] = wrap_angle(poses[:, 2] + rng.normal(0.0, sim.yaw_wobble_rad, len(poses)))
    ranges = sim.lidar.corrupt(raycast(grid, poses, sim.lidar), rng)
    angles = sim.lidar.angles()
    scans = tuple(Scan(r, angles, pose_world=p) for r, p in zip(ranges, poses, strict=True))
    return ScanSet(world.name, scans)


def load_scan_set(spec: str, sim: SimScans, rng: np.random.Generator) -> ScanSet:
    """A CARMEN log (by suffix, see :data:`CARMEN_SUFFIXES`), a ROS 2 bag with ground truth
    (:func:`~testbed.io.bags.bag_scans`) or a world to simulate."""
    from testbed.io.bags import bag_scans, is_bag

    if is_bag(spec):
        path = Path(spec)
        name = path.parent.name if path.name == "bag" else path.stem
        return ScanSet(name, bag_scans(spec))
    if Path(spec).suffix in CARMEN_SUFFIXES:
        log = read_carmen(spec)
        return ScanSet(log.name.removesuffix("-corrected"), log.scans)
    return simulate_scans(resolve_world(spec), sim, rng)


@stage("coral_eval")
class EvalConfig:
    """The accuracy-vs-error evaluation.

    Args:
        coral: CorAl's parameters.
        p2p: Point-to-point baseline's parameters.
        p2l: Point-to-line baseline's parameters.
        ndt: D2D-NDT score baseline's parameters.
        perturbations: Misalignments of the training set.
        methods: Scorers to evaluate, by name (CorAl and the baselines by default).
        errors_m: Translation errors tested (m).
        pair_kinds: Pair kinds to evaluate (:data:`PAIR_KINDS`).
        max_pairs: Most pairs drawn per scan set and kind (train and test alike).
        distant_min_m: Least distance between the scans of a ``distant`` pair (m).
        min_shared: Least :func:`shared_fraction` of a pair at its true poses.
        shared_gate_m: Gate of :func:`shared_fraction` (m).
        refine_gate_m: Correspondence gate of the ICP that refines each pair's source
            pose before use (m); ``None`` keeps the poses as given.
        refine_max_m: Pairs whose ICP moves the source more than this are dropped (m).
        refine_max_rad: Pairs whose ICP turns the source more than this are dropped.
        sim: How world specs are turned into scans.
        seed: Seeds pair sampling, perturbations and simulated noise.
    """

    coral: Coral = field(default_factory=Coral)
    p2p: PointToPoint = field(default_factory=PointToPoint)
    p2l: PointToLine = field(default_factory=PointToLine)
    ndt: NDTScore = field(default_factory=NDTScore)
    perturbations: Perturbations = field(default_factory=Perturbations)
    methods: tuple[str, ...] = SCORER_NAMES
    errors_m: Annotated[tuple[PositiveFloat, ...], Field(min_length=1)] = ERRORS_M
    pair_kinds: Annotated[tuple[PairKind, ...], Field(min_length=1)] = PAIR_KINDS
    max_pairs: Count = 300
    distant_min_m: NonNegativeFloat = 3.0
    min_shared: Probability = 0.3
    shared_gate_m: PositiveFloat = 0.2
    refine_gate_m: PositiveFloat | None = 0.3
    refine_max_m: NonNegativeFloat = 0.2
    refine_max_rad: NonNegativeFloat = math.radians(3.0)
    sim: SimScans = field(default_factory=SimScans)
    seed: NonNegativeInt = 0

    @field_validator("methods")
    @classmethod
    def _known_methods(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        bad = [m for m in value if m not in SCORER_NAMES]
        if bad or not value:
            problem = f"unknown methods {bad}" if bad else "name at least one method"
            raise ValueError(f"{problem}; use {sorted(SCORER_NAMES)}")
        return value

    @property
    def scorers(self) -> tuple[Scorer, ...]:
        """The scorers of :attr:`methods`, in that order."""
        by_name = {s.name: s for s in self._all_scorers}
        return tuple(by_name[m] for m in self.methods)

    @property
    def _all_scorers(self) -> tuple[Scorer, ...]:
        return (self.coral, self.p2p, self.p2l, self.ndt)


def sample_pairs(
    scan_set: ScanSet, kind: str, config: EvalConfig, rng: np.random.Generator
) -> list[tuple[Scan, Scan]]:
    """Up to ``config.max_pairs`` random pairs of a kind that share structure when aligned.

    With ``config.refine_gate_m`` set, the source scan's pose is first refined by ICP
    against the reference (a cleaner "aligned" label than the log's SLAM poses); pairs
    whose correction exceeds ``config.refine_max_m`` / ``config.refine_max_rad`` are
    dropped as unreliable.
    """
    idx = pair_indices(scan_set.poses(), kind, config.distant_min_m)
    out: list[tuple[Scan, Scan]] = []
    for k, j in idx[rng.permutation(len(idx))]:
        a, b = scan_set.scans[k], scan_set.scans[j]
        if config.refine_gate_m is not None:
            pose = refine_pose(a.points_world(), b.points(), b.pose_world, config.refine_gate_m)
            delta = relative(b.pose_world, pose)
            if (
                np.hypot(delta[0], delta[1]) > config.refine_max_m
                or abs(delta[2]) > config.refine_max_rad
            ):
                continue
            b = replace(b, pose_world=pose)
        if shared_fraction(a, b, config.shared_gate_m) >= config.min_shared:
            out.append((a, b))
            if len(out) == config.max_pairs:
                break
    return out


@dataclass(frozen=True)
class EvalResult:
    """The curves and the classifiers behind them (keyed ``(method, pair_kind)``)."""

    rows: tuple[AccuracyRow, ...]
    classifiers: dict[tuple[str, str], AlignmentClassifier]

    def accuracy(self, method: str, pair_kind: str, error_m: float) -> float:
        """The accuracy of one method and kind at one error (NaN if not evaluated)."""
        for r in self.rows:
            if (r.method, r.pair_kind) == (method, pair_kind) and math.isclose(r.error_m, error_m):
                return r.accuracy
        return math.nan


def _stage(progress: Progress | None, name: str) -> Callable[[int, int], None] | None:
    if progress is None:
        return None
    return lambda done, total: progress(name, done, total)


def evaluate(
    train: Sequence[ScanSet],
    test: Sequence[ScanSet],
    config: EvalConfig,
    progress: Progress | None = None,
) -> EvalResult:
    """Train every scorer's classifier on ``train``, measure accuracy vs error on ``test``.

    Args:
        train: Scan sets to train on (pairs drawn from each).
        test: Scan sets to test on.
        config: Scorers, perturbations, errors and pair sampling.
        progress: Called as ``progress(stage, done, total)`` per scan pair.

    Raises:
        InputError: No usable pairs in the train or test sets.
    """
    rng = np.random.default_rng(config.seed)
    train_name = "+".join(s.name for s in train)
    test_name = "+".join(s.name for s in test)
    rows: list[AccuracyRow] = []
    classifiers: dict[tuple[str, str], AlignmentClassifier] = {}
    for kind in config.pair_kinds:
        train_pairs = [p for s in train for p in sample_pairs(s, kind, config, rng)]
        test_pairs = [p for s in test for p in sample_pairs(s, kind, config, rng)]
        if not test_pairs:
            raise InputError(
                f"no {kind} test pairs share structure", field="test", hint="lower min_shared"
            )
        offsets = error_offsets(len(test_pairs), config.errors_m, rng)
        train_seed = int(rng.integers(2**32))
        for scorer in config.scorers:
            stage = f"{scorer.name} {kind}"
            x, y = training_set(
                train_pairs,
                scorer,
                config.perturbations,
                np.random.default_rng(train_seed),
                _stage(progress, f"train {stage}"),
            )
            clf = fit_classifier(scorer, x, y)
            classifiers[(scorer.name, kind)] = clf
            called = _test_calls(clf, test_pairs, offsets, _stage(progress, f"test {stage}"))
            aligned = called[:, 0].mean()
            for e, err in enumerate(config.errors_m):
                misaligned = 1.0 - called[:, e + 1].mean()
                rows.append(
                    AccuracyRow(
                        method=scorer.name,
                        pair_kind=kind,
                        error_m=float(err),
                        accuracy=float(0.5 * (aligned + misaligned)),
                        accuracy_aligned=float(aligned),
                        accuracy_misaligned=float(misaligned),
                        n=len(test_pairs),
                        train=train_name,
                        test=test_name,
                    )
                )
    return EvalResult(tuple(rows), classifiers)


def _test_calls(
    clf: AlignmentClassifier,
    pairs: Sequence[tuple[Scan, Scan]],
    offsets: NDArray[np.float64],
    progress: Callable[[int, int], None] | None,
) -> NDArray[np.bool_]:
    """``(P, 1 + E)`` whether each pair is called aligned: at truth, then at each error."""
    out = np.zeros((len(pairs), 1 + offsets.shape[1]), dtype=bool)
    for k, (a, b) in enumerate(pairs):
        poses_b = compose(b.pose_world, np.concatenate([np.zeros((1, 3)), offsets[k]]))
        p = clf.p_aligned_features(pair_features(clf.scorer, a, a.pose_world, b, poses_b))
        out[k] = p >= 0.5
        if progress is not None:
            progress(k + 1, len(pairs))
    return out


def write_accuracy_csv(rows: Sequence[AccuracyRow], path: str | Path) -> Path:
    """Write the curves as CSV with :data:`ACCURACY_COLUMNS`; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(ACCURACY_COLUMNS)
        w.writerows([getattr(r, c) for c in ACCURACY_COLUMNS] for r in rows)
    return path


def read_accuracy_csv(path: str | Path) -> tuple[AccuracyRow, ...]:
    """Read a CSV written by :func:`write_accuracy_csv`."""
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", source=path, hint="run testbed coral-eval --out DIR")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = set(ACCURACY_COLUMNS) - set(reader.fieldnames or ())
        if missing:
            raise InputError(f"missing columns {sorted(missing)}", source=path)
        return tuple(
            AccuracyRow(
                method=d["method"],
                pair_kind=d["pair_kind"],
                error_m=float(d["error_m"]),
                accuracy=float(d["accuracy"]),
                accuracy_aligned=float(d["accuracy_aligned"]),
                accuracy_misaligned=float(d["accuracy_misaligned"]),
                n=int(d["n"]),
                train=d["train"],
                test=d["test"],
            )
            for d in reader
        )


def run_coral_eval(
    train_specs: Sequence[str],
    test_specs: Sequence[str],
    config: EvalConfig,
    out_dir: str | Path | None = None,
    progress: Progress | None = None,
) -> EvalResult:
    """Load the scan sets, evaluate, and write ``accuracy.csv``, ``accuracy.png`` and
    one ``classifier-<method>-<kind>.json`` per classifier into ``out_dir`` (if given).

    Args:
        train_specs: CARMEN log paths or world specs to train on.
        test_specs: CARMEN log paths or world specs to test on.
        config: The evaluation.
        out_dir: Results folder; ``None`` writes nothing.
        progress: See :func:`evaluate`.
    """
    if not train_specs or not test_specs:
        raise InputError("need at least one train and one test source", field="train/test")
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(1,)))
    train = [load_scan_set(s, config.sim, rng) for s in train_specs]
    test = [load_scan_set(s, config.sim, rng) for s in test_specs]
    result = evaluate(train, test, config, progress)
    if out_dir is not None:
        from testbed.figures.coral import plot_accuracy  # matplotlib: only when writing
        from testbed.figures.folder_page import write_folder_page

        out = Path(out_dir)
        write_accuracy_csv(result.rows, out / "accuracy.csv")
        plot_accuracy(result.rows, out / "accuracy.png")
        for (method, kind), clf in result.classifiers.items():
            clf.save(out / f"classifier-{method}-{kind}.json")
        write_folder_page(out, f"CorAl evaluation: {out.name}")
    return result


# Most consecutive training pairs drawn from each training source of the online monitor.
MONITOR_TRAIN_PAIRS = 300


def train_monitor_classifier(
    train_specs: Sequence[str], lidar: LidarSpec, spacing_m: float, path: Path, seed: int
) -> Path:
    """Train CorAl's classifier on consecutive scan pairs and save it to ``path``.

    Args:
        train_specs: World specs (simulated with ``lidar`` every ``spacing_m``) or CARMEN logs.
        lidar: The lidar to simulate.
        spacing_m: Distance between consecutive simulated scans (m).
        path: JSON file to write.
        seed: Seeds the simulation, pair sampling and perturbations.
    """
    config = EvalConfig(
        max_pairs=MONITOR_TRAIN_PAIRS,
        refine_gate_m=None,
        sim=SimScans(lidar=lidar, spacing_m=spacing_m),
        seed=seed,
    )
    rng = np.random.default_rng(seed)
    pairs = [
        p
        for spec in train_specs
        for p in sample_pairs(load_scan_set(spec, config.sim, rng), "consecutive", config, rng)
    ]
    x, y = training_set(pairs, config.coral, config.perturbations, rng)
    return fit_classifier(config.coral, x, y).save(path)
