"""One closed-loop experiment: drive a world's route on the MCL estimate and score it.

:func:`run_experiment` is a short list of named steps (build world and grid, build the
simulator, filter and follower, drive, evaluate); :func:`save_results` writes the results
folder with the resolved configuration beside the numbers. Library code never prints;
a caller that wants a progress bar passes ``progress``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from testbed.control.pure_pursuit import TIME_ROUNDING_STEPS, PurePursuit, PursuitConfig
from testbed.experiments.metrics import ape, rpe_per_metre, statistics, write_tum
from testbed.localisation.mcl import MCLConfig, MonteCarloLocalizer
from testbed.records import config_from_dict
from testbed.sim.motion import OdometryNoise
from worlds import LidarSpec, OccupancyGrid, Scan, World
from worlds.catalog import resolve_world
from worlds.errors import InputError
from worlds.generators import route_clearance
from worlds.records import frozen_array
from worlds.se2 import compose, relative, segment_lengths

# Spawn key of the filter's random stream. The simulator draws its lidar and odometry
# streams from ``SeedSequence(seed).spawn(2)`` (keys 0 and 1); key 2 keeps the filter's
# stream independent of both while coming from the same seed.
MCL_STREAM_KEY = 2

# RPE per metre needs at least one 1 m stretch of ground-truth path.
RPE_DELTA_M = 1.0

OUTCOMES = ("reached", "collided", "stuck", "timed_out")

# CorAl flags a step whose P(aligned) falls below this (the classifier's decision boundary).
CORAL_FLAG = 0.5

# Progress callback: ``progress(t_s, time_limit_s)`` after every control step.
Progress = Callable[[float, float], None]
# Called with each step's scan and the estimate after the filter saw it.
Observer = Callable[[Scan, NDArray[np.float64]], None]


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything one run depends on; the same config and seed give the same run.

    Args:
        world: World spec for :func:`worlds.catalog.resolve_world` (shipped name,
            ``generator:key=value,...`` or a YAML path).
        route: Route of the world to drive; ``None`` is the world's default route.
        path_xy: A polyline ``((x, y), ...)`` (world frame, m) to drive instead of a route,
            e.g. a planned path; the robot starts on its first point facing the second.
        seed: Seeds the simulator (lidar and odometry noise) and the filter.
        grid_resolution_m: Cell size of the robot's map (m).
        lidar: The simulated lidar (also the filter's sensor model).
        odometry: The simulator's odometry noise.
        mcl: Filter parameters.
        control: Pure-pursuit tuning; ``control.max_time_s`` is the run's time limit.
        dt_s: Control, lidar and filter period (s).
        init_std: Standard deviations ``(x_m, y_m, yaw_rad)`` of the initial particle
            cloud around the route's first pose (a diagonal covariance).
        coral_classifier: A CorAl classifier file (``testbed coral-eval`` writes
            ``classifier-coral-consecutive.json``); when given, every step scores the new
            scan against the previous one at the estimates (online introspection).
    """

    world: str = "warehouse"
    route: str | None = None
    path_xy: tuple[tuple[float, float], ...] | None = None
    seed: int = 0
    grid_resolution_m: float = 0.05
    lidar: LidarSpec = field(default_factory=LidarSpec)
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    mcl: MCLConfig = field(default_factory=MCLConfig)
    control: PursuitConfig = field(default_factory=PursuitConfig)
    dt_s: float = 0.1
    init_std: tuple[float, float, float] = (0.1, 0.1, 0.05)
    coral_classifier: str | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt_s) and self.dt_s > 0.0):
            raise InputError(f"must be positive, got {self.dt_s!r}", field="dt_s")
        if not (math.isfinite(self.grid_resolution_m) and self.grid_resolution_m > 0.0):
            raise InputError(
                f"must be positive, got {self.grid_resolution_m!r}", field="grid_resolution_m"
            )
        std = tuple(float(s) for s in self.init_std)
        if len(std) != 3 or not all(math.isfinite(s) and s >= 0.0 for s in std):
            raise InputError(
                f"need three non-negative numbers, got {self.init_std!r}", field="init_std"
            )
        object.__setattr__(self, "init_std", std)
        if self.path_xy is not None:
            path = np.asarray(self.path_xy, dtype=float)
            if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
                raise InputError(
                    f"need at least two (x, y) points, got shape {path.shape}", field="path_xy"
                )
            if not np.all(np.isfinite(path)):
                raise InputError("NaN or infinite coordinate", field="path_xy")
            if self.route is not None:
                raise InputError("give a route or a path, not both", field="path_xy")
            object.__setattr__(self, "path_xy", tuple(map(tuple, path.tolist())))

    @property
    def init_cov(self) -> NDArray[np.float64]:
        """``(3, 3)`` initial covariance (m^2, m^2, rad^2)."""
        return np.diag(np.square(self.init_std))

    @property
    def time_limit_s(self) -> float:
        return self.control.max_time_s

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration as plain YAML types."""
        return {
            "world": self.world,
            "route": self.route,
            "path_xy": None if self.path_xy is None else [list(p) for p in self.path_xy],
            "seed": self.seed,
            "grid_resolution_m": self.grid_resolution_m,
            "dt_s": self.dt_s,
            "init_std": list(self.init_std),
            "coral_classifier": self.coral_classifier,
            "lidar": asdict(self.lidar),
            "odometry": asdict(self.odometry),
            "mcl": asdict(self.mcl),
            "control": asdict(self.control),
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> ExperimentConfig:
        """A config from a mapping (the experiment YAML); missing keys keep defaults.

        Raises:
            InputError: An unknown key (named with its section) or a bad value.
        """
        sections: dict[str, Callable[[Any], Any]] = {
            "lidar": lambda d: config_from_dict(LidarSpec, d, "lidar"),
            "odometry": lambda d: config_from_dict(OdometryNoise, d, "odometry"),
            "mcl": MCLConfig.from_dict,
            "control": lambda d: config_from_dict(PursuitConfig, d, "control"),
        }
        known = {f.name for f in fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in values.items():
            if key not in known:
                raise InputError(
                    f"unknown experiment parameter {key!r}",
                    field=key,
                    hint=f"known parameters: {', '.join(sorted(known))}",
                )
            if key in sections:
                kwargs[key] = sections[key](value)
            elif key == "init_std":
                kwargs[key] = tuple(value)
            elif key == "path_xy" and value is not None:
                kwargs[key] = tuple(tuple(p) for p in value)
            else:
                kwargs[key] = value
        return cls(**kwargs)


@dataclass(frozen=True)
class RunResult:
    """One closed-loop run: per-step series and how it ended.

    Row 0 is the start (before the first command); row ``k > 0`` is the state after
    control step ``k``: the true pose and the filter's estimate after its update.

    Args:
        t_s: ``(T,)`` simulated time (s).
        pose_true: ``(T, 3)`` true world poses ``(x_m, y_m, yaw_rad)``.
        pose_est: ``(T, 3)`` estimated poses, map (= world) frame: the last MCL mean
            carried forward by the odometry since that filter update.
        cov: ``(T, 3, 3)`` MCL covariances (m^2, rad^2).
        n_particles: ``(T,)`` particle counts.
        error_m: ``(T,)`` position error ``||xy_est - xy_true||`` (m).
        heading_error_rad: ``(T,)`` ``|wrap(yaw_est - yaw_true)|`` (rad).
        coral_p_aligned: ``(T,)`` CorAl's P(aligned) of each step's scan against the
            previous one at the estimates; ``nan`` on the first step and without a
            ``coral_classifier``.
        outcome: ``reached``, ``collided``, ``stuck`` or ``timed_out``.
        distance_m: Ground-truth path length driven (m).
        duration_s: Simulated time of the run (s).
        wall_s: Wall-clock time of the drive step (s).
    """

    t_s: NDArray[np.float64]
    pose_true: NDArray[np.float64]
    pose_est: NDArray[np.float64]
    cov: NDArray[np.float64]
    n_particles: NDArray[np.int64]
    error_m: NDArray[np.float64]
    heading_error_rad: NDArray[np.float64]
    coral_p_aligned: NDArray[np.float64]
    outcome: str
    distance_m: float
    duration_s: float
    wall_s: float
    world: World = field(compare=False, repr=False)
    grid: OccupancyGrid = field(compare=False, repr=False)

    ARRAYS = (
        "t_s",
        "pose_true",
        "pose_est",
        "cov",
        "n_particles",
        "error_m",
        "heading_error_rad",
        "coral_p_aligned",
    )

    def summary(self) -> dict[str, Any]:
        """Scalar results with SI-unit keys (APE/RPE with evo's definitions).

        Where the world marks regions (aisles, corridors), ``ape_mean_in_regions_m``,
        ``ape_mean_outside_regions_m`` and the two ``ape_median_...`` keys split the error
        by where the robot truly was (``nan`` for a side it never visited). The median is
        the robust one: an error made in an aisle and carried into the open area after it
        counts outside.
        """
        trans = statistics(self.error_m)
        heading = statistics(self.heading_error_rad)
        out: dict[str, Any] = {
            "ape_rmse_m": trans.rmse,
            "ape_mean_m": trans.mean,
            "ape_max_m": trans.max,
            "ape_heading_rmse_rad": heading.rmse,
        }
        if self.world.regions:
            inside = self.world.in_regions(self.pose_true[:, :2])
            for key, mask in (("in", inside), ("outside", ~inside)):
                part = self.error_m[mask]
                out[f"ape_mean_{key}_regions_m"] = float(part.mean()) if part.size else math.nan
                out[f"ape_median_{key}_regions_m"] = (
                    float(np.median(part)) if part.size else math.nan
                )
        if self.distance_m >= RPE_DELTA_M:
            rpe = rpe_per_metre(self.pose_true, self.pose_est, RPE_DELTA_M)
            if rpe.translation_m.size:
                out["rpe_rmse_m_per_m"] = statistics(rpe.translation_m / rpe.path_m).rmse
        scored = np.isfinite(self.coral_p_aligned)
        if scored.any():
            out["coral_flagged_steps"] = int((self.coral_p_aligned[scored] < CORAL_FLAG).sum())
            out["coral_p_aligned_min"] = float(self.coral_p_aligned[scored].min())
        out.update(
            distance_m=self.distance_m,
            duration_s=self.duration_s,
            real_time_factor=self.duration_s / self.wall_s if self.wall_s > 0 else math.inf,
            reached=self.outcome == "reached",
            collisions=int(self.outcome == "collided"),
            outcome=self.outcome,
        )
        return out


@dataclass(frozen=True)
class _Setup:
    world: World
    grid: OccupancyGrid
    route_poses: NDArray[np.float64]


def run_experiment(
    config: ExperimentConfig, progress: Progress | None = None, observe: Observer | None = None
) -> RunResult:
    """Build the world, drive its route on the MCL estimate, and evaluate the run.

    Args:
        config: The experiment.
        progress: Called as ``progress(t_s, time_limit_s)`` after every control step.
        observe: Called as ``observe(scan, pose_est)`` for every row of the result (the
            start included), e.g. to evaluate metrics on the scans the robot really saw.

    Raises:
        InputError: Unknown world or route, or a bad parameter.
    """
    setup = _build_world(config)
    return _drive(config, setup, progress, observe)


def _build_world(config: ExperimentConfig) -> _Setup:
    """Step 1: the world, the robot's map, and the route's waypoint poses."""
    from testbed.sim.simulator import RobotSpec

    world = resolve_world(config.world)
    grid = OccupancyGrid.from_world(world, config.grid_resolution_m)
    if config.path_xy is not None:
        return _Setup(world, grid, _path_poses(np.array(config.path_xy)))
    route = world.route_poses(config.route)
    if len(route) < 2:
        raise InputError("a route needs at least two waypoints", field="route")
    # Pure pursuit drives the straight segments between waypoints: each must leave room
    # for the robot's disc.
    radius = RobotSpec().radius_m
    clearance = route_clearance(world, config.route)
    blocked = np.flatnonzero(clearance < radius)
    if blocked.size:
        names = world.routes[config.route or world.default_route]
        k = int(blocked[0])
        raise InputError(
            f"the segment {names[k]} -> {names[k + 1]} passes {clearance[k]:.2f} m from an "
            f"obstacle or the bounds, closer than the robot's radius {radius} m",
            source=config.world,
            field="route",
            hint="add a waypoint that leads around the obstacle",
        )
    return _Setup(world, grid, route)


def _path_poses(path_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(K, 3)`` poses along a polyline, each facing the next point (the last, the previous
    segment's heading)."""
    d = np.diff(path_xy, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    return np.column_stack([path_xy, np.append(yaw, yaw[-1])])


def _drive(
    config: ExperimentConfig, setup: _Setup, progress: Progress | None, observe: Observer | None
) -> RunResult:
    """Steps 2-4: build simulator, filter and follower; drive; evaluate."""
    from testbed.sim.simulator import Simulator  # pybullet: imported only when driving

    start = setup.route_poses[0]
    mcl_rng = np.random.default_rng(
        np.random.SeedSequence(config.seed, spawn_key=(MCL_STREAM_KEY,))
    )
    mcl = MonteCarloLocalizer(setup.grid, config.lidar, config.mcl, rng=mcl_rng)
    follower = PurePursuit(setup.route_poses[:, :2], config.control)
    # Integer step count, so the time limit does not depend on float accumulation.
    max_steps = math.ceil(config.time_limit_s / config.dt_s - TIME_ROUNDING_STEPS)

    monitor = None
    if config.coral_classifier is not None:
        from quality.coral_classifier import load_classifier
        from testbed.localisation.coral_monitor import CoralMonitor

        monitor = CoralMonitor(load_classifier(config.coral_classifier), CORAL_FLAG)
    coral: list[float] = []

    ts: list[float] = []
    true: list[NDArray[np.float64]] = []
    est: list[NDArray[np.float64]] = []
    covs: list[NDArray[np.float64]] = []
    counts: list[int] = []

    # Between filter updates (gated by update_min_d / update_min_a) the estimate is the
    # last filter mean carried forward by the odometry since then, as nav2 publishes it
    # through the map -> odom transform; steering on the stale mean would lag by up to
    # update_min_d. The covariance is the filter's, not propagated.
    anchor_mean = np.zeros(3)
    anchor_odom = np.zeros(3)

    def record(
        t: float, pose: NDArray[np.float64], odom: NDArray[np.float64], fresh: bool, scan: Scan
    ):
        nonlocal anchor_mean, anchor_odom
        mean, cov = mcl.estimate()
        if fresh:
            anchor_mean, anchor_odom = mean, np.asarray(odom, dtype=float)
        current = compose(anchor_mean, relative(anchor_odom, odom)).reshape(3)
        ts.append(t)
        true.append(np.asarray(pose, dtype=float))
        est.append(current)
        covs.append(cov)
        counts.append(mcl.n_particles)
        coral.append(math.nan if monitor is None else monitor.update(scan, current).p_aligned)
        if observe is not None:
            observe(scan, current)
        return current

    wall0 = time.perf_counter()
    outcome = "timed_out"
    with Simulator(
        setup.world, lidar=config.lidar, odometry=config.odometry, seed=config.seed
    ) as sim:
        sim.reset(start)
        mcl.init_pose(start, config.init_cov)
        # The first update only stores the odometry origin.
        scan = sim.scan(0.0)
        mcl.update(sim.odom_pose, scan)
        estimate = record(0.0, sim.pose, sim.odom_pose, True, scan)
        for k in range(max_steps):
            t = k * config.dt_s
            cmd = follower.command(estimate, t)
            if cmd.done or cmd.stuck:
                outcome = "reached" if cmd.done else "stuck"
                break
            step = sim.step(cmd.v_mps, cmd.w_radps, config.dt_s)
            t_next = (k + 1) * config.dt_s
            scan = sim.scan(t_next)
            fresh = mcl.update(step.odom_pose, scan)
            estimate = record(t_next, step.pose_true, step.odom_pose, fresh, scan)
            if progress is not None:
                progress(t_next, config.time_limit_s)
            if step.collided:
                outcome = "collided"
                break
    wall_s = time.perf_counter() - wall0
    return _evaluate(ts, true, est, covs, counts, coral, outcome, wall_s, setup)


def _evaluate(
    ts: list[float],
    true: list[NDArray[np.float64]],
    est: list[NDArray[np.float64]],
    covs: list[NDArray[np.float64]],
    counts: list[int],
    coral: list[float],
    outcome: str,
    wall_s: float,
    setup: _Setup,
) -> RunResult:
    """Step 5: stack the series and compute the per-step errors."""
    pose_true = np.array(true).reshape(-1, 3)
    pose_est = np.array(est).reshape(-1, 3)
    err = ape(pose_true, pose_est)
    return RunResult(
        t_s=frozen_array(ts),
        pose_true=frozen_array(pose_true),
        pose_est=frozen_array(pose_est),
        cov=frozen_array(np.array(covs).reshape(-1, 3, 3)),
        n_particles=frozen_array(counts, np.int64),
        error_m=frozen_array(err.translation_m),
        heading_error_rad=frozen_array(err.heading_rad),
        coral_p_aligned=frozen_array(coral),
        outcome=outcome,
        distance_m=float(segment_lengths(pose_true).sum()),
        duration_s=float(ts[-1]),
        wall_s=wall_s,
        world=setup.world,
        grid=setup.grid,
    )


STEPS_COLUMNS = (
    "t_s",
    "x",
    "y",
    "yaw",
    "x_est",
    "y_est",
    "yaw_est",
    "cov_xx",
    "cov_xy",
    "cov_yy",
    "cov_yawyaw",
    "n_particles",
    "error_m",
    "coral_p_aligned",
)

RESULT_FILES = (
    "config.yaml",
    "summary.json",
    "steps.csv",
    "groundtruth.tum",
    "estimate.tum",
    "run.npz",
    "run.png",
)


def save_results(result: RunResult, config: ExperimentConfig, out_dir: str | Path) -> Path:
    """Write a run's results folder (see :data:`RESULT_FILES`); returns the folder.

    Args:
        result: The run.
        config: The configuration it ran with (written resolved, as ``config.yaml``).
        out_dir: Folder to write into; created if missing, files in it overwritten.
    """
    from testbed.figures.runs import plot_run  # matplotlib: imported only when plotting

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(config.to_dict(), sort_keys=False))
    (out / "summary.json").write_text(json.dumps(result.summary(), indent=2) + "\n")
    # One row per step; repr gives the shortest text that reads back to the same float.
    cov = result.cov
    columns = [
        result.t_s[:, None],
        result.pose_true,
        result.pose_est,
        np.stack([cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1], cov[:, 2, 2]], axis=-1),
    ]
    rows = np.concatenate(columns, axis=1).tolist()
    lines = [",".join(STEPS_COLUMNS)] + [
        ",".join([*map(repr, row), str(n), repr(e), repr(c)])
        for row, n, e, c in zip(
            rows,
            result.n_particles.tolist(),
            result.error_m.tolist(),
            result.coral_p_aligned.tolist(),
            strict=True,
        )
    ]
    (out / "steps.csv").write_text("\n".join(lines) + "\n")
    write_tum(out / "groundtruth.tum", result.t_s, result.pose_true)
    write_tum(out / "estimate.tum", result.t_s, result.pose_est)
    np.savez_compressed(
        out / "run.npz", **{name: getattr(result, name) for name in RunResult.ARRAYS}
    )
    plot_run(
        result.world,
        result.grid,
        result.t_s,
        result.pose_true,
        result.pose_est,
        result.cov,
        result.error_m,
        out / "run.png",
        title=f"{result.world.name}: {result.outcome}, "
        f"APE rmse {result.summary()['ape_rmse_m']:.3f} m over {result.distance_m:.1f} m",
    )
    return out
