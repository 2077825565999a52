"""The ``actors:`` section of the experiment spec: people and forklifts, and where they go.

People are moved by the social-force model of :mod:`testbed.sim.social_force`, with the
constants pedsim_ros and lightsfm document (robotics-upo/lightsfm ``include/sfm.hpp``;
srl-freiburg/pedsim_ros ``3rdparty/libpedsim``): relaxation time 0.5 s, ``lambda`` 2.0,
``gamma`` 0.35, ``n`` 2, ``n'`` 3, desired speed ``N(1.34, 0.26)`` m/s (pedsim's ``vmax``),
radius 0.35 m, and pedsim's force factors (libpedsim's desired 1.0; pedsim_ros's
``PedsimSimulator.cfg`` social 5.1, obstacle 10 with ``sigma`` 0.2 m, group coherence 2.0
and repulsion 1.0). lightsfm's desired 2.0 with social 2.1 makes two people walking
head-on brush each other (0.33 m between centres, measured): the desired force corrects
the sideways step faster than the weaker social force makes it. Forklifts are box footprints that
follow their path at a set speed and yield to nobody (no anchor testbed models them).

Where they go: ``paths`` (waypoint lists in world metres) and ``routes`` (the world's named
routes) are the ways; each person and each forklift walks one of them, assigned in turn.
``at_end`` says what happens at a way's last waypoint: ``reverse`` (walk back), ``loop``
(on to the first waypoint) or ``respawn`` (the last waypoint is a sink and the first a
source: the actor reappears there). How many people: ``people``, or ``density_per_m2``
people per square metre of the map's free space.

Real people: ``replay`` lists trajectory files (:func:`testbed.io.trajectories.read_tracks`:
ETH/UCY frame files, CSVs with a column map), each placed into the world by a transform
(:class:`ReplaySpec`) and replayed by :class:`testbed.sim.replay.ReplayedTracks` instead of
simulated people (forklifts may drive among them).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from pydantic import ValidationInfo, field_validator

from worlds.config import Count, Flag, NonNegativeFloat, NonNegativeInt, PositiveFloat, Real, stage

# A way: at least two (x, y) waypoints in world metres.
Way = tuple[tuple[Real, Real], ...]


@stage("actors.social_force")
class SocialForceSpec:
    """The social-force model's constants (lightsfm's names, pedsim's values).

    Args:
        relaxation_time_s: ``tau`` of the desired force ``(v0 e - v) / tau`` (s).
        lambda_importance: Weight of the velocity difference in the interaction vector
            ``t = lambda (v_i - v_j) + e_ij`` (Moussaid-Helbing 2009).
        gamma: ``B = gamma |t|``, the interaction range (m per unit of ``|t|``).
        n: Angular decay of the turning force.
        n_prime: Angular decay of the decelerating force.
        force_desired: Factor on the desired force.
        force_social: Factor on the person-person (and person-robot) force.
        force_obstacle: Factor on the obstacle force ``exp(-(d - r) / sigma)`` (m/s^2).
        sigma_obstacle_m: Its decay length (m).
        force_group_coherence: Pull toward the group's centre once a member is farther
            than ``(size - 1) / 2`` m from it.
        force_group_repulsion: Push between members of a group that overlap.
        neighbour_radius_m: People farther apart than this ignore each other (pedsim: 10).
        waypoint_radius_m: A waypoint counts as reached this close to it (m).
        max_substep_s: The control period is split into Euler steps at most this long
            (pedsim's 24 Hz is 0.042 s).
    """

    relaxation_time_s: PositiveFloat = 0.5
    lambda_importance: NonNegativeFloat = 2.0
    gamma: PositiveFloat = 0.35
    n: NonNegativeFloat = 2.0
    n_prime: NonNegativeFloat = 3.0
    force_desired: NonNegativeFloat = 1.0
    force_social: NonNegativeFloat = 5.1
    force_obstacle: NonNegativeFloat = 10.0
    sigma_obstacle_m: PositiveFloat = 0.2
    force_group_coherence: NonNegativeFloat = 2.0
    force_group_repulsion: NonNegativeFloat = 1.0
    neighbour_radius_m: PositiveFloat = 10.0
    waypoint_radius_m: PositiveFloat = 0.5
    max_substep_s: PositiveFloat = 0.05


@stage("actors.replay")
class ReplaySpec:
    """One trajectory file replayed as people: a file position ``p`` plays at
    ``R(yaw_rad) p + offset_m`` in the world, and a file time ``t`` at the simulated time
    ``time_offset_s + (t - t0) / time_scale``, ``t0`` being the file's first time.

    Args:
        file: The trajectory file (a path, as the shell sees it).
        columns: A column map (one name per column: ``frame`` or ``time``, ``id``, ``x``,
            ``y``, ``-`` to drop one; :data:`testbed.io.trajectories.COLUMN_NAMES`), a
            layout name (``eth_ucy``, ``obsmat``, ``thor``, ``atc``), or none: the file's
            header, else ``eth_ucy`` (whitespace) or ``thor`` (CSV).
        frame_period_s: Seconds per frame of a ``frame`` column (UCY: 0.04).
        time_unit_s: Seconds per unit of a ``time`` column (ATC's milliseconds: 0.001).
        length_unit_m: Metres per unit of the positions (ATC's millimetres: 0.001).
        offset_m: Where the file's origin lies in the world (m).
        yaw_rad: The file's frame turned by this about its origin (rad).
        time_offset_s: The simulated time at which the file's first row plays (s); a
            negative offset starts the replay part way through the file.
        time_scale: File seconds per simulated second (2 plays twice as fast).
    """

    file: str
    columns: tuple[str, ...] | str | None = None
    frame_period_s: PositiveFloat = 0.04
    time_unit_s: PositiveFloat = 1.0
    length_unit_m: PositiveFloat = 1.0
    offset_m: tuple[Real, Real] = (0.0, 0.0)
    yaw_rad: Real = 0.0
    time_offset_s: Real = 0.0
    time_scale: PositiveFloat = 1.0


@stage("actors")
class ActorsSpec:
    """People and forklifts that move in the world (none by default).

    Args:
        people: How many people walk (or use ``density_per_m2``).
        density_per_m2: People per square metre of the map's free space; when positive
            it sets the count (``people`` must then be 0).
        paths: Ways as waypoint lists ``((x, y), ...)`` (world frame, m).
        routes: Names of the world's routes to use as ways, besides ``paths``; with
            neither, every route of the world.
        at_end: At a way's last waypoint: ``reverse``, ``loop`` or ``respawn`` (sink to
            source).
        start_at: ``random``: people start anywhere along their ways; ``first``: at their
            way's first waypoint (a source), walking forward (one person, or one group,
            per way).
        group_size: People walk in groups of this size (one way, one direction and one
            desired speed per group, the group forces holding it together).
        see_robot: People see the robot and avoid it like another person; otherwise it
            is invisible to them (CrowdNav's ``robot.visible = false``).
        speed_mean_mps: Mean desired speed (m/s); pedsim's ``vmax ~ N(1.34, 0.26)``.
        speed_std_mps: Its standard deviation (m/s).
        min_speed_mps: Desired speeds are drawn no slower than this (m/s).
        radius_m: A person's radius (m), their disc in the lidar and for collisions.
        forklifts: How many forklifts drive.
        forklift_speed_mps: Their speed (m/s); they never yield.
        forklift_length_m: Footprint length, along the direction of travel (m).
        forklift_width_m: Footprint width (m).
        start_clearance_m: Nobody is placed closer than this to the robot's start (m).
        social_force: The people's model.
        replay: Trajectory files replayed as people (:class:`ReplaySpec`); with any,
            ``people`` and ``density_per_m2`` must be 0 (``radius_m`` is the replayed
            people's radius).
    """

    people: NonNegativeInt = 0
    density_per_m2: NonNegativeFloat = 0.0
    paths: tuple[Way, ...] = ()
    routes: tuple[str, ...] = ()
    at_end: Literal["reverse", "loop", "respawn"] = "reverse"
    start_at: Literal["random", "first"] = "random"
    group_size: Count = 1
    see_robot: Flag = True
    speed_mean_mps: PositiveFloat = 1.34
    speed_std_mps: NonNegativeFloat = 0.26
    min_speed_mps: PositiveFloat = 0.3
    radius_m: PositiveFloat = 0.35
    forklifts: NonNegativeInt = 0
    forklift_speed_mps: PositiveFloat = 1.5
    forklift_length_m: PositiveFloat = 2.0
    forklift_width_m: PositiveFloat = 1.0
    start_clearance_m: NonNegativeFloat = 1.5
    social_force: SocialForceSpec = dataclasses.field(default_factory=SocialForceSpec)
    replay: tuple[ReplaySpec, ...] = ()

    @field_validator("paths")
    @classmethod
    def _ways_have_two_points(cls, value: tuple[Way, ...]) -> tuple[Way, ...]:
        for i, way in enumerate(value):
            if len(way) < 2:
                raise ValueError(f"path {i} needs at least two (x, y) waypoints")
        return value

    @field_validator("density_per_m2")
    @classmethod
    def _count_or_density(cls, value: float, info: ValidationInfo) -> float:
        if value > 0.0 and info.data.get("people", 0) > 0:
            raise ValueError("give people or density_per_m2, not both")
        return value

    @field_validator("replay")
    @classmethod
    def _replay_or_simulated(
        cls, value: tuple[ReplaySpec, ...], info: ValidationInfo
    ) -> tuple[ReplaySpec, ...]:
        if value and (info.data.get("people", 0) > 0 or info.data.get("density_per_m2", 0) > 0):
            raise ValueError("replayed people replace simulated ones: set people and density 0")
        return value

    @property
    def enabled(self) -> bool:
        """Whether any actor moves."""
        return self.simulated or bool(self.replay)

    @property
    def simulated(self) -> bool:
        """Whether the social-force crowd has anybody to move (people or forklifts)."""
        return self.people > 0 or self.density_per_m2 > 0.0 or self.forklifts > 0
