"""One closed-loop experiment: drive a world's route on the localiser's estimate and score it.

:func:`run_experiment` is a short list of named steps: build the world, its grid and the
route; build the simulator, localiser and follower; drive them in the one closed loop
(:mod:`testbed.loop`); evaluate. :func:`~testbed.experiments.results.save_results`
writes the results folder. Library code never prints; a caller that wants a progress bar
passes ``progress``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from testbed.control.local_controller import LocalController
from testbed.control.mitigation import Mitigation, alignable_replanner
from testbed.control.pure_pursuit import TIME_ROUNDING_STEPS, PurePursuit
from testbed.control.recoveries import Recoveries
from testbed.experiments.metrics import ape
from testbed.experiments.places import tour_path
from testbed.experiments.records import CORAL_FLAG, RunResult
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.introspection import (
    COMPONENTS,
    IntrospectionMonitor,
    load_combiner,
    train_map_classifier,
)
from testbed.localisation.mcl import MonteCarloLocalizer
from testbed.localisation.protocol import Localiser, particle_count
from testbed.localisation.registry import make_localiser
from testbed.loop import ClosedLoop, LoopStep, follow_path
from testbed.sim.actor_set import build_actors
from testbed.sim.records import ActorTracks
from worlds import OccupancyGrid, Scan, World
from worlds.catalog import resolve_world
from worlds.errors import InputError
from worlds.generators import route_clearance
from worlds.records import frozen_array
from worlds.se2 import segment_lengths

# Spawn key of the localiser's random stream. The simulator draws its lidar and odometry
# streams from ``SeedSequence(seed).spawn(2)`` (keys 0 and 1); key 2 keeps the
# localiser's stream independent of both while coming from the same seed.
MCL_STREAM_KEY = 2

# Progress callback: ``progress(t_s, time_limit_s)`` after every control step.
Progress = Callable[[float, float], None]
# Called with each step's scan and the estimate after the localiser saw it.
Observer = Callable[[Scan, NDArray[np.float64]], None]


@dataclass(frozen=True)
class _Setup:
    world: World
    grid: OccupancyGrid
    route_poses: NDArray[np.float64]


def localiser_rng(seed: int) -> np.random.Generator:
    """The localiser's random stream for a run seed (see :data:`MCL_STREAM_KEY`)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(MCL_STREAM_KEY,)))


def run_experiment(
    config: ExperimentConfig,
    progress: Progress | None = None,
    observe: Observer | None = None,
    *,
    on_step: Callable[[LoopStep], None] | None = None,
    wrap_localiser: Callable[[Localiser], Localiser] | None = None,
    world: World | None = None,
    grid: OccupancyGrid | None = None,
) -> RunResult:
    """Build the world, drive its route on the localiser's estimate, and evaluate the run.

    Args:
        config: The experiment.
        progress: Called as ``progress(t_s, time_limit_s)`` after every control step.
        observe: Called as ``observe(scan, pose_est)`` for every row of the result (the
            start included), e.g. to evaluate metrics on the scans the robot really saw.
        on_step: Called with every loop step (the start included), e.g. to record a bag.
        wrap_localiser: Replaces the spec's localiser by ``wrap_localiser(localiser)``
            (e.g. one that sees its inputs as a bag stores them).
        world, grid: ``config.world`` and its grid at ``config.grid_resolution_m``, when
            the caller has them already (a sweep worker's cache); built when ``None``.

    Raises:
        InputError: Unknown world or route, or a bad parameter.
    """
    setup = _build_world(config, world, grid)
    return _drive(config, setup, progress, observe, on_step, wrap_localiser)


def _build_world(
    config: ExperimentConfig, world: World | None, grid: OccupancyGrid | None
) -> _Setup:
    """Step 1: the world, the robot's map, and the route's waypoint poses (a map without
    routes drives its automatic tour, :func:`~testbed.experiments.places.tour_path`)."""
    world = resolve_world(config.world) if world is None else world
    grid = OccupancyGrid.from_world(world, config.grid_resolution_m) if grid is None else grid
    if config.path_xy is not None:
        return _Setup(world, grid, _path_poses(np.array(config.path_xy)))
    if config.route is None and not world.routes:
        # A map without routes: its automatic tour.
        tour = tour_path(grid, config.robot.planning_radius_m, config.places)
        return _Setup(world, grid, _path_poses(tour))
    try:
        route = world.route_poses(config.route)
    except InputError as exc:  # the world's error, about the spec's field
        raise InputError(exc.problem, source=exc.source, field="route", hint=exc.hint) from None
    if len(route) < 2:
        raise InputError("a route needs at least two waypoints", field="route")
    # Pure pursuit drives the straight segments between waypoints: each must leave room
    # for the robot's disc.
    radius = config.robot.radius_m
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
    config: ExperimentConfig,
    setup: _Setup,
    progress: Progress | None,
    observe: Observer | None,
    on_step: Callable[[LoopStep], None] | None,
    wrap_localiser: Callable[[Localiser], Localiser] | None,
) -> RunResult:
    """Steps 2-4: build simulator, localiser and follower; drive; evaluate."""
    from testbed.sim.simulator import Simulator  # pybullet: imported only when driving

    localiser = make_localiser(config, setup.grid, localiser_rng(config.seed))
    if wrap_localiser is not None:
        localiser = wrap_localiser(localiser)
    follower = PurePursuit(setup.route_poses[:, :2], config.control)
    avoidance = None
    radius_m, lidar = config.robot.radius_m, config.lidar
    if config.avoidance.enabled:
        avoidance = LocalController(follower, config.avoidance, radius_m, config.dt_s, lidar)
    recoveries = Recoveries(config.recovery, radius_m, config.dt_s, lidar)
    monitor = build_monitor(config, setup.grid, localiser) if config.monitor.enabled else None
    # Integer step count, so the time limit does not depend on float accumulation.
    max_steps = math.ceil(config.time_limit_s / config.dt_s - TIME_ROUNDING_STEPS)
    coral_monitor = None
    if config.coral_classifier is not None:
        from quality.coral.classifier import load_classifier
        from testbed.localisation.coral_monitor import CoralMonitor

        coral_monitor = CoralMonitor(
            load_classifier(config.coral_classifier), CORAL_FLAG, lidar=config.lidar
        )
    steps: list[LoopStep] = []
    coral: list[float] = []
    counts: list[int] = []
    actions: list[str] = []
    action = [""]
    log = MonitorLog()
    mitigation: Mitigation | None = None

    def act(name: str) -> None:
        action[0] = name

    def record(step: LoopStep) -> None:
        steps.append(step)
        actions.append(action[0])
        action[0] = ""
        counts.append(particle_count(localiser))
        coral.append(
            math.nan
            if coral_monitor is None
            else coral_monitor.update(step.scan, step.estimate).p_aligned
        )
        log.record(len(steps) - 1, step, monitor, config.monitor.period_steps, mitigation)
        if observe is not None:
            observe(step.scan, step.estimate)
        if on_step is not None:
            on_step(step)
        if progress is not None and step.t_s > 0.0:
            progress(step.t_s, config.time_limit_s)

    crowd = build_actors(config.actors, setup.world, setup.grid, config.seed, config.robot.radius_m)
    wall0 = time.perf_counter()
    with Simulator(setup.world, config.lidar, config.robot, config.odometry, actors=crowd) as sim:
        loop = ClosedLoop(sim, config.dt_s, localiser)
        mitigation = _mitigation(config, setup.grid, loop, follower)
        first = loop.reset(setup.route_poses[0], config.init_cov, seed=config.seed)
        record(first)
        outcome = follow_path(
            loop,
            follower,
            first,
            max_steps,
            on_step=record,
            stop_on_collision=not config.recovery.continue_after_contact,
            avoidance=avoidance,
            recoveries=recoveries,
            speed_scale=lambda: mitigation.speed_scale,
            on_action=act,
        )
    wall_s = time.perf_counter() - wall0
    result = evaluate_steps(
        steps, counts, coral, outcome, wall_s, setup.world, setup.grid, actions, log
    )
    if crowd is None:
        return result
    return dataclasses.replace(
        result,
        contact=frozen_array([s.contact for s in steps], np.str_),
        actors=ActorTracks.stack([s.actors for s in steps]),
        robot_radius_m=config.robot.radius_m,
    )


class MonitorLog:
    """The monitor's and the mitigation's per-step series."""

    def __init__(self) -> None:
        self.components: list[NDArray[np.float64]] = []
        self.risk: list[float] = []
        self.flag: list[bool] = []
        self.mitigation: list[str] = []

    def record(
        self,
        index: int,
        step: LoopStep,
        monitor: IntrospectionMonitor | None,
        period: int,
        mitigation: Mitigation | None,
    ) -> None:
        flagged = self.flag[-1] if self.flag else False
        if monitor is None or index % period:
            self.components.append(np.full(len(COMPONENTS), math.nan))
            self.risk.append(math.nan)
            self.flag.append(flagged)
            self.mitigation.append("")
            return
        check = monitor.update(step.scan, step.estimate, step.cov)
        self.components.append(check.components)
        self.risk.append(check.risk)
        self.flag.append(check.flagged)
        done = (
            ""
            if mitigation is None
            else mitigation.observe(
                step.t_s, check.flagged, step.estimate, step.cov, check.alpha, step.odom_pose
            )
        )
        self.mitigation.append(done)


def build_monitor(
    config: ExperimentConfig, grid: OccupancyGrid, localiser: Localiser
) -> IntrospectionMonitor:
    """The introspection monitor of ``config.monitor`` for a map and a localiser: its
    scan-to-map classifier trained on the map (seeded), the alignability layers from the
    cache (:func:`~testbed.experiments.alignability_layers.load_or_build`), the sensor
    model the localiser's own ``log_likelihoods(poses, scan)`` where it has one (MCL), and
    otherwise MCL's likelihood field on the map with ``config.mcl``."""
    from testbed.experiments.alignability_layers import load_or_build

    cfg = config.monitor
    rng = np.random.default_rng(cfg.train_seed)
    classifier = train_map_classifier(grid, config.lidar, cfg.train_poses, rng)
    layers = load_or_build(grid, config.lidar).map
    combiner = load_combiner(cfg.combiner) if cfg.combiner is not None else None
    log_likelihoods = getattr(localiser, "log_likelihoods", None)
    if log_likelihoods is None:
        sensor = MonteCarloLocalizer(grid, config.lidar, config.mcl, rng=rng)
        log_likelihoods = sensor.log_likelihoods
    return IntrospectionMonitor(
        grid, config.lidar, classifier, layers, log_likelihoods, combiner, cfg.threshold
    )


def _mitigation(
    config: ExperimentConfig, grid: OccupancyGrid, loop: ClosedLoop, follower: PurePursuit
) -> Mitigation:
    """The configured policy, wired to the loop and the follower."""
    cfg = config.mitigation
    replan = None
    if cfg.policy == "replan_via_alignable":
        from quality.alignability.layers import costmap_for_grid
        from testbed.experiments.alignability_layers import load_or_build

        layers = load_or_build(grid, config.lidar).map
        cost = costmap_for_grid(layers, grid, config.costmap.layer)
        replan = alignable_replanner(
            follower,
            grid,
            cost,
            cfg.replan_ahead_m,
            cfg.replan_weight,
            config.robot.planning_radius_m,
        )

    def relocalise(pose: NDArray[np.float64], cov: NDArray[np.float64]) -> None:
        loop.inject(pose, cov, cfg.relocalise_particles, cfg.relocalise_share)

    return Mitigation(cfg, relocalise=relocalise, replan=replan, restart=loop.relocalise)


def evaluate_steps(
    steps: list[LoopStep],
    counts: list[int],
    coral: list[float],
    outcome: str,
    wall_s: float,
    world: World,
    grid: OccupancyGrid,
    actions: list[str] | None = None,
    log: MonitorLog | None = None,
) -> RunResult:
    """Step 5: stack the series and compute the per-step errors.

    Args:
        steps: The loop's steps (or a replayed bag's), the start first.
        counts: The localiser's particle count at each step.
        coral: CorAl's P(aligned) at each step (NaN where not scored).
        outcome: How the run ended.
        wall_s: Wall-clock time of the drive (s).
        world: The world driven (its regions split the APE).
        grid: The localiser's map.
        actions: What the robot did at each step besides following (``None``: nothing,
            as in a replayed bag).
        log: The monitor's and the mitigation's series (``None``: no monitor).
    """
    if actions is None:
        actions = [""] * len(steps)
    if log is None:
        log = MonitorLog()
        for i, step in enumerate(steps):
            log.record(i, step, None, 1, None)
    pose_true = np.array([s.pose_true for s in steps]).reshape(-1, 3)
    pose_est = np.array([s.estimate for s in steps]).reshape(-1, 3)
    err = ape(pose_true, pose_est)
    return RunResult(
        t_s=frozen_array([s.t_s for s in steps]),
        pose_true=frozen_array(pose_true),
        pose_est=frozen_array(pose_est),
        cov=frozen_array(np.array([s.cov for s in steps]).reshape(-1, 3, 3)),
        n_particles=frozen_array(counts, np.int64),
        error_m=frozen_array(err.translation_m),
        heading_error_rad=frozen_array(err.heading_rad),
        coral_p_aligned=frozen_array(coral),
        collided=frozen_array([s.collided for s in steps], bool),
        action=frozen_array(actions, np.str_),
        monitor=frozen_array(np.array(log.components).reshape(-1, len(COMPONENTS))),
        monitor_risk=frozen_array(log.risk),
        monitor_flag=frozen_array(log.flag, bool),
        mitigation=frozen_array(log.mitigation, np.str_),
        outcome=outcome,
        distance_m=float(segment_lengths(pose_true).sum()),
        duration_s=float(steps[-1].t_s),
        wall_s=wall_s,
        world=world,
        grid=grid,
    )
