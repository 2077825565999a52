"""The environment's configuration: the experiment spec plus what an episode needs."""

from __future__ import annotations

import dataclasses
from typing import Literal

from pydantic import ValidationInfo, field_validator

from testbed.experiments.spec import ExperimentConfig
from worlds.config import NonNegativeFloat, PositiveFloat, stage
from worlds.lidar import LidarSpec


def _default_lidar() -> LidarSpec:
    """A 12 m lidar with 2 cm noise and 60 beams (nav2 AMCL's ``max_beams``): shorter and
    sparser than the experiment's 30 m, 360-beam scanner, so steps stay cheap."""
    return LidarSpec(beams=60, max_range_m=12.0, range_noise_std_m=0.02)


@stage("env")
class NavEnvConfig(ExperimentConfig):
    """Everything a :class:`~testbed.gym.env.NavigationEnv` depends on besides a cost layer.

    The experiment spec's sections (``robot``, ``lidar``, ``odometry``, ``mcl``,
    ``grid_resolution_m``, ``dt_s``, ``init_std``, and ``world`` when the env is made
    without one) mean here what they mean for a drive; ``route``, ``path_xy`` and ``seed``
    must stay empty (episodes draw their start and goal and are seeded by ``reset``), and
    ``control``, ``planner`` and ``costmap`` are there for agents that plan and follow
    paths through the env. The lidar defaults to a 60-beam, 12 m scanner: its beams are
    the observation's ranges.

    Args:
        localisation: ``ground_truth`` (the estimate is the true pose: fast, for RL) or
            ``localiser`` (the spec's ``localiser`` section: MCL by default, ``icp_ekf``
            or a user class, on the scans and the noisy odometry; the estimate is the
            localiser's, carried forward by odometry between updates). ``mcl`` is
            ``localiser`` with ``localiser.name`` left at ``mcl``.
        max_speed_mps: Speed of action ``v = +-1`` (m/s).
        max_turn_radps: Turn rate of action ``w = +-1`` (rad/s).
        goal_radius_m: The goal is reached when the true position is this close (m).
        min_goal_distance_m: Random goals are at least this far from the start (m).
        spawn_clearance_m: Random starts and goals are at cells at least this far from
            the nearest occupied cell (m); more than the robot radius plus two cells.
        progress_reward: Reward per metre of progress towards the goal.
        progress: How progress is measured: ``euclidean`` (the straight-line distance
            to the goal falls) or ``geodesic`` (the distance along free space falls,
            :mod:`testbed.gym.geodesic`: a goal behind an obstacle is no local optimum).
        time_penalty: Subtracted every step.
        goal_reward: Added when the goal is reached.
        collision_penalty: Subtracted on a collision or leaving the bounds.
        cost: ``error`` (indicator of a localisation error above ``error_threshold_m``)
            or ``layer`` (a cost layer at the true position; needs ``cost_layer``).
        error_threshold_m: Localisation error (m) above which ``cost="error"`` is 1.
        render_pixels_per_m: Scale of ``render()`` frames (px / m).
        info: ``full`` (every key of the env's info, see :mod:`testbed.gym.env`) or
            ``lean`` (only the scalars ``cost``, ``localisation_error_m``,
            ``is_success`` and ``collided``: what training reads, and less for a vector
            env to move and merge every step).
    """

    # Episodes have their own start and goal (no route, no path) and are seeded by reset.
    route: None = None
    path_xy: None = None
    seed: None = None
    lidar: LidarSpec = dataclasses.field(default_factory=_default_lidar)
    localisation: Literal["ground_truth", "localiser", "mcl"] = "ground_truth"
    max_speed_mps: PositiveFloat = 1.0
    max_turn_radps: PositiveFloat = 1.5
    goal_radius_m: PositiveFloat = 0.5
    min_goal_distance_m: NonNegativeFloat = 3.0
    spawn_clearance_m: PositiveFloat = 0.5
    progress_reward: NonNegativeFloat = 1.0
    progress: Literal["euclidean", "geodesic"] = "euclidean"
    time_penalty: NonNegativeFloat = 0.01
    goal_reward: NonNegativeFloat = 10.0
    collision_penalty: NonNegativeFloat = 10.0
    cost: Literal["error", "layer"] = "error"
    error_threshold_m: PositiveFloat = 0.3
    render_pixels_per_m: PositiveFloat = 16.0
    info: Literal["full", "lean"] = "full"

    @field_validator("localisation")
    @classmethod
    def _mcl_is_the_localiser(cls, value: str, info: ValidationInfo) -> str:
        spec = info.data.get("localiser")
        if value == "mcl" and spec is not None and spec.name != "mcl":
            raise ValueError(
                f"'mcl' but localiser.name is {spec.name!r}; use localisation: localiser"
            )
        return value

    @field_validator("spawn_clearance_m")
    @classmethod
    def _room_for_the_robot(cls, value: float, info: ValidationInfo) -> float:
        robot, resolution = info.data.get("robot"), info.data.get("grid_resolution_m")
        if robot is not None and resolution is not None:
            floor = robot.radius_m + 2.0 * resolution
            if value < floor:
                raise ValueError(
                    f"{value} m leaves no margin around a robot of radius {robot.radius_m} m "
                    f"on a {resolution} m grid (use at least {floor:g} m)"
                )
        return value
