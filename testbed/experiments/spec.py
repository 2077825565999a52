"""The experiment spec: one typed, frozen configuration tree for every job.

:class:`ExperimentConfig` composes one section per stage: ``robot``
(:class:`~worlds.robot.RobotSpec`, the only place a radius lives), ``lidar``
(:class:`~worlds.lidar.LidarSpec`), ``odometry`` (:class:`~testbed.sim.motion.OdometryNoise`),
``mcl`` (MCL's parameters, :class:`~testbed.localisation.config.MCLConfig`), ``control``
(:class:`~testbed.control.pure_pursuit.PursuitConfig`), ``planner``
(:class:`PlannerSpec`), ``costmap`` (:class:`CostMapSpec`), ``places`` (sampled pairs and
the automatic tour, :class:`PlacesSpec`), ``localiser`` (which localiser runs,
:class:`~testbed.localisation.registry.LocaliserSpec`), ``icp_ekf`` (the ICP-EKF's
parameters, :class:`~testbed.localisation.icp_ekf.IcpEkfConfig`), ``avoidance``
(:class:`~testbed.control.local_controller.AvoidanceConfig`), ``recovery``
(:class:`~testbed.control.recoveries.RecoveryConfig`), ``monitor``
(:class:`~testbed.localisation.introspection.MonitorConfig`) and ``mitigation``
(:class:`~testbed.control.mitigation.MitigationConfig`), beside the world, the route or
path, the seed and the timing. ``testbed drive`` and ``testbed regress`` read it as it
is; the comparison (:class:`~testbed.studies.compare.CompareConfig`), the
alignability study and the gym env (:class:`~testbed.gym.config.NavEnvConfig`) extend it
with their own fields. :func:`load_spec` reads a YAML file into any of them (errors name
the file and the dotted field); :func:`~worlds.config.to_plain` gives it back as YAML
types, which every results folder holds as ``config.yaml``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationInfo, field_validator

from planners import DEFAULT_PLANNER, DEFAULT_WEIGHT, DYNAMICS_COSTS, PLANNERS
from quality.alignability.layers import LAYERS
from testbed.control.local_controller import AvoidanceConfig
from testbed.control.mitigation import MitigationConfig
from testbed.control.pure_pursuit import PursuitConfig
from testbed.control.recoveries import RecoveryConfig
from testbed.localisation.config import MCLConfig
from testbed.localisation.icp_ekf import IcpEkfConfig
from testbed.localisation.introspection import MonitorConfig
from testbed.localisation.registry import LocaliserSpec
from testbed.sim.actor_config import ActorsSpec
from testbed.sim.motion import OdometryNoise
from worlds.config import (
    Count,
    Flag,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    Real,
    from_mapping,
    stage,
)
from worlds.lidar import LidarSpec
from worlds.robot import RobotSpec
from worlds.world import read_yaml

S = TypeVar("S")

# The source study cropped its lidar to this range to provoke localisation errors (m);
# the comparison and the alignability study default to it.
STUDY_LIDAR_RANGE_M = 6.0


def study_lidar() -> LidarSpec:
    """The default lidar of the source study's experiments: cropped to 6 m."""
    return LidarSpec(max_range_m=STUDY_LIDAR_RANGE_M)


@stage("planner")
class PlannerSpec:
    """How paths are planned (:func:`planners.plan`).

    Args:
        name: OMPL planner (:data:`planners.PLANNERS`).
        weight: The risk-aware objective is ``length + weight * integral of cost ds``.
        time_limit_s: Wall-clock cap per path (s). The planner's iteration budget ends the
            search long before it on the shipped worlds (under a second), so the same seed
            gives the same path on any machine and under any load (with parallel runs
            beside it); a search the clock stops is not reproducible.
        seed: OMPL's seed; each path is planned once and driven with every run seed.
        allow_unknown: Let paths cross a map's unknown cells (nav2's ``allow_unknown``).
            The simulated robot cannot drive into unknown space, so this is for maps
            whose unknown cells are known to be open; by default they are invalid and
            kept at the planning clearance like walls.
        dynamics_weight: Weight of a map of dynamics' cost in the objective (0: ignored,
            today's plans).
        dynamics_cost: ``intensity`` (avoid busy cells) or ``upstream`` (do not move against
            the flow; needs ``bit_star`` or ``fmt_star``), :data:`planners.DYNAMICS_COSTS`.
        dynamics_map: A map of dynamics (CLiFF CSV or XML, or ``testbed dynamics-map``'s
            NPZ), or none.
    """

    name: str = DEFAULT_PLANNER
    weight: NonNegativeFloat = DEFAULT_WEIGHT
    time_limit_s: PositiveFloat = 30.0
    seed: NonNegativeInt = 0
    allow_unknown: Flag = False
    dynamics_weight: NonNegativeFloat = 0.0
    dynamics_cost: str = "intensity"
    dynamics_map: str | None = None

    @field_validator("dynamics_cost")
    @classmethod
    def _known_dynamics_cost(cls, value: str) -> str:
        if value not in DYNAMICS_COSTS:
            raise ValueError(f"unknown dynamics cost; use one of {', '.join(DYNAMICS_COSTS)}")
        return value

    @field_validator("name")
    @classmethod
    def _known_planner(cls, value: str) -> str:
        if value not in PLANNERS:
            raise ValueError(f"unknown planner; use one of {', '.join(PLANNERS)}")
        return value


@stage("costmap")
class CostMapSpec:
    """The cost map risk-aware paths avoid.

    Args:
        layer: The alignability layer it comes from
            (:data:`quality.alignability.layers.LAYERS`).
    """

    layer: str = "alpha_nobili"

    @field_validator("layer")
    @classmethod
    def _known_layer(cls, value: str) -> str:
        if value not in LAYERS:
            raise ValueError(f"unknown alignability layer; use one of {', '.join(LAYERS)}")
        return value


@stage("places")
class PlacesSpec:
    """Start/goal pairs and tours on maps without their own (:mod:`testbed.experiments.places`).

    Args:
        seed: Seeds ``pairs: random:N``; the same seed draws the same pairs.
        min_separation_m: Straight-line distance a sampled pair's ends keep at least (m).
        tour_points: Places the automatic tour of a map without routes visits.
        tour_radius_m: The tour's places lie within this distance of its start, the
            map's most open spot (m), which keeps a tour on a large building drivable
            within ``control.max_time_s``.
    """

    seed: NonNegativeInt = 0
    min_separation_m: PositiveFloat = 8.0
    tour_points: Count = 4
    tour_radius_m: PositiveFloat = 12.0


@stage("")
class ExperimentConfig:
    """Everything one run depends on; the same config and seed give the same run.

    Args:
        world: World spec for :func:`worlds.catalog.resolve_world` (shipped name,
            ``generator:key=value,...`` or a YAML path).
        route: Route of the world to drive; ``None`` is the world's default route.
        path_xy: A polyline ``((x, y), ...)`` (world frame, m) to drive instead of a route,
            e.g. a planned path; the robot starts on its first point facing the second.
        seed: Seeds the simulator (lidar and odometry noise) and the localiser.
        grid_resolution_m: Cell size of the robot's map (m).
        dt_s: Control, lidar and localiser period (s).
        init_std: Standard deviations ``(x_m, y_m, yaw_rad)`` of the initial particle
            cloud around the start pose (a diagonal covariance).
        coral_classifier: A CorAl classifier file (``testbed coral-eval`` writes
            ``classifier-coral-consecutive.json``); when given, every step scores the new
            scan against the previous one at the estimates (online introspection).
        robot: The robot's body and planning clearance.
        lidar: The simulated lidar (also the localiser's sensor model).
        odometry: The simulator's odometry noise.
        mcl: MCL's parameters (used when ``localiser.name`` is ``mcl``).
        control: Pure-pursuit tuning; ``control.max_time_s`` is the run's time limit.
        planner: How paths are planned (comparisons).
        costmap: The cost map risk-aware paths avoid (comparisons).
        places: Sampled pairs and the automatic tour of a map without routes.
        localiser: Which localiser runs (``mcl``, ``icp_ekf`` or a user class
            ``module:Class``, :class:`~testbed.localisation.registry.LocaliserSpec`).
        icp_ekf: The ICP-EKF's parameters (used when ``localiser.name`` is ``icp_ekf``).
        avoidance: Local obstacle avoidance from the live scan (on by default).
        recovery: Recovery behaviours when the robot makes no progress.
        monitor: The introspection monitor (scan-to-map CorAl, likelihood, alignability,
            covariance; off by default).
        mitigation: What the robot does on the monitor's flag (``none`` by default).
        actors: People and forklifts moving in the world
            (:class:`~testbed.sim.actor_config.ActorsSpec`; none by default).
    """

    world: str = "warehouse"
    route: str | None = None
    path_xy: tuple[tuple[Real, Real], ...] | None = None
    seed: NonNegativeInt = 0
    grid_resolution_m: PositiveFloat = 0.05
    dt_s: PositiveFloat = 0.1
    init_std: tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat] = (0.1, 0.1, 0.05)
    coral_classifier: str | None = None
    robot: RobotSpec = dataclasses.field(default_factory=RobotSpec)
    lidar: LidarSpec = dataclasses.field(default_factory=LidarSpec)
    odometry: OdometryNoise = dataclasses.field(default_factory=OdometryNoise)
    mcl: MCLConfig = dataclasses.field(default_factory=MCLConfig)
    control: PursuitConfig = dataclasses.field(default_factory=PursuitConfig)
    planner: PlannerSpec = dataclasses.field(default_factory=PlannerSpec)
    costmap: CostMapSpec = dataclasses.field(default_factory=CostMapSpec)
    places: PlacesSpec = dataclasses.field(default_factory=PlacesSpec)
    localiser: LocaliserSpec = dataclasses.field(default_factory=LocaliserSpec)
    icp_ekf: IcpEkfConfig = dataclasses.field(default_factory=IcpEkfConfig)
    avoidance: AvoidanceConfig = dataclasses.field(default_factory=AvoidanceConfig)
    recovery: RecoveryConfig = dataclasses.field(default_factory=RecoveryConfig)
    monitor: MonitorConfig = dataclasses.field(default_factory=MonitorConfig)
    mitigation: MitigationConfig = dataclasses.field(default_factory=MitigationConfig)
    actors: ActorsSpec = dataclasses.field(default_factory=ActorsSpec)

    @field_validator("path_xy")
    @classmethod
    def _path_or_route(
        cls, value: tuple[tuple[float, float], ...] | None, info: ValidationInfo
    ) -> tuple[tuple[float, float], ...] | None:
        if value is None:
            return value
        if len(value) < 2:
            raise ValueError("need at least two (x, y) points")
        if info.data.get("route") is not None:
            raise ValueError("give a route or a path, not both")
        return value

    @field_validator("mitigation")
    @classmethod
    def _mitigation_needs_monitor(
        cls, value: MitigationConfig, info: ValidationInfo
    ) -> MitigationConfig:
        monitor = info.data.get("monitor")
        if value.policy != "none" and monitor is not None and not monitor.enabled:
            raise ValueError(f"policy {value.policy!r} acts on the monitor: set monitor.enabled")
        return value

    @property
    def init_cov(self) -> NDArray[np.float64]:
        """``(3, 3)`` initial covariance (m^2, m^2, rad^2)."""
        return np.diag(np.square(self.init_std))

    @property
    def time_limit_s(self) -> float:
        return self.control.max_time_s


def experiment_part(config: ExperimentConfig, **changes: Any) -> ExperimentConfig:
    """The :class:`ExperimentConfig` fields of a config that extends it, as one, with
    ``changes`` (e.g. the run's seed and path) applied."""
    names = [f.name for f in dataclasses.fields(ExperimentConfig)]
    return ExperimentConfig(**{**{name: getattr(config, name) for name in names}, **changes})


def load_spec(cls: type[S], path: str | Path, overrides: dict[str, Any] | None = None) -> S:
    """A spec from a YAML file, with dotted-key ``overrides`` applied on top.

    Raises:
        InputError: A missing or unreadable file, or a value the spec rejects, naming the
            file and the dotted field.
    """
    values = read_yaml(path)
    values = {} if values is None else values
    if overrides and isinstance(values, Mapping):
        values = {**values, **overrides}
    return from_mapping(cls, values, source=path)
