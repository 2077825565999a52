"""The records a run produces: its per-step series and its summary.

:class:`RunResult` holds the arrays of one closed-loop run; :class:`RunSummary` its
scalar results, with SI-unit names documented once here. ``summary.json`` is a
:class:`RunSummary` written as strict JSON (a value that does not apply is ``null``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from testbed.control.recoveries import BEHAVIOURS
from testbed.experiments.metrics import rpe_per_metre, statistics
from testbed.experiments.social import path_irregularity, social_metrics, time_not_moving
from testbed.sim.records import ActorTracks
from testbed.sim.replay import tracks_in_obstacles
from worlds import OccupancyGrid, World

# RPE per metre needs at least one 1 m stretch of ground-truth path.
RPE_DELTA_M = 1.0

# CorAl flags a step whose P(aligned) falls below this (the classifier's decision boundary).
CORAL_FLAG = 0.5


@dataclass(frozen=True)
class RunSummary:
    """Scalar results of one run (APE and RPE with evo's definitions).

    Args:
        ape_rmse_m: Root mean square of the position error over the steps (m).
        ape_mean_m: Mean position error (m).
        ape_max_m: Largest position error (m).
        ape_heading_rmse_rad: Root mean square of the heading error (rad).
        ape_mean_in_regions_m: Where the world marks regions (aisles, corridors), the
            mean error while the robot truly was in one (m); ``None`` for a world
            without regions, NaN (``null`` in JSON) for a side it never visited.
        ape_median_in_regions_m: The same, median: the robust one, since an error made
            in an aisle and carried into the open area after it counts outside.
        ape_mean_outside_regions_m: Mean error outside the regions (m).
        ape_median_outside_regions_m: Median error outside the regions (m).
        rpe_rmse_m_per_m: evo's RPE (``evo_rpe tum ... --delta 1 --delta_unit m
            --pairs_from_reference``): rmse of the translation error of the relative
            pose over every 1 m of ground-truth path (m per metre); ``None`` for a run
            shorter than 1 m.
        coral_flagged_steps: Steps whose CorAl P(aligned) fell below :data:`CORAL_FLAG`;
            ``None`` without a CorAl classifier.
        coral_p_aligned_min: The smallest CorAl P(aligned) of the run.
        distance_m: Ground-truth path length driven (m).
        duration_s: Simulated time of the run (s).
        real_time_factor: Simulated time over the wall-clock time of the drive.
        reached: The robot reached the goal (by its estimate).
        collisions: Steps whose command was blocked by an obstacle (at most 1 unless
            ``recovery.continue_after_contact``).
        avoided_steps: Steps where local avoidance changed the follower's command.
        recoveries: Recovery behaviours run.
        outcome: ``reached``, ``collided`` (an obstacle), ``collided_person``,
            ``collided_forklift``, ``stuck``, ``aborted`` (recoveries exhausted) or
            ``timed_out``.
        time_not_moving_s: Time the robot stood still (HuNavSim's ``time_not_moving``,
            :mod:`testbed.experiments.social`).
        path_irregularity_rad: Mean angle between heading and the direction to the run's
            end (SocNavBench's ``path_irregularity``).
        person_collisions: Steps the robot's motion was blocked by a person (HuNavSim's
            robot-on-person collisions); ``None`` without actors.
        forklift_collisions: Steps the robot ran into a forklift or one ran into it.
        person_on_robot_contacts: Steps a person walked into the robot (came within
            HuNavSim's 0.02 m of its disc by walking nearer; its person-on-robot
            collisions), without the robot's motion being blocked.
        min_person_distance_m: Smallest distance between the robot's disc and a person's.
        intimate_time_s: Time the nearest person was within 0.45 m (discs apart).
        personal_time_s: Time between 0.45 and 1.2 m.
        social_time_s: Time between 1.2 and 3.6 m.
        person_steps_in_obstacles: Steps times people whose centre lay on an occupied
            cell of the map (replayed real tracks can; simulated people never do).
        first_in_obstacle_s: When the first of them was (s); ``None`` without any.
    """

    ape_rmse_m: float
    ape_mean_m: float
    ape_max_m: float
    ape_heading_rmse_rad: float
    ape_mean_in_regions_m: float | None
    ape_median_in_regions_m: float | None
    ape_mean_outside_regions_m: float | None
    ape_median_outside_regions_m: float | None
    rpe_rmse_m_per_m: float | None
    coral_flagged_steps: int | None
    coral_p_aligned_min: float | None
    distance_m: float
    duration_s: float
    real_time_factor: float
    reached: bool
    collisions: int
    avoided_steps: int
    recoveries: int
    outcome: str
    time_not_moving_s: float
    path_irregularity_rad: float
    person_collisions: int | None = None
    forklift_collisions: int | None = None
    person_on_robot_contacts: int | None = None
    min_person_distance_m: float | None = None
    intimate_time_s: float | None = None
    personal_time_s: float | None = None
    social_time_s: float | None = None
    person_steps_in_obstacles: int | None = None
    first_in_obstacle_s: float | None = None


@dataclass(frozen=True)
class RunResult:
    """One closed-loop run: per-step series and how it ended.

    Row 0 is the start (before the first command); row ``k > 0`` is the state after
    control step ``k``: the true pose and the localiser's estimate after its update.

    Args:
        t_s: ``(T,)`` simulated time (s).
        pose_true: ``(T, 3)`` true world poses ``(x_m, y_m, yaw_rad)``.
        pose_est: ``(T, 3)`` estimated poses, map (= world) frame: the last localiser
            mean carried forward by the odometry since that update.
        cov: ``(T, 3, 3)`` localiser covariances (m^2, rad^2).
        n_particles: ``(T,)`` particle counts.
        error_m: ``(T,)`` position error ``||xy_est - xy_true||`` (m).
        heading_error_rad: ``(T,)`` ``|wrap(yaw_est - yaw_true)|`` (rad).
        coral_p_aligned: ``(T,)`` CorAl's P(aligned) of each step's scan against the
            previous one at the estimates; ``nan`` on the first step and without a
            ``coral_classifier``.
        collided: ``(T,)`` the step's command was blocked by an obstacle.
        action: ``(T,)`` what the robot did at each step besides following its path:
            ``""``, ``avoid`` (the local controller changed the command) or the recovery
            behaviour that started there (:mod:`testbed.control.recoveries`).
        monitor: ``(T, 4)`` the introspection monitor's components
            (:data:`testbed.localisation.introspection.COMPONENTS`) on the steps it checked,
            NaN elsewhere and without a monitor.
        monitor_risk: ``(T,)`` the score its flag thresholds (the combined P(error >
            failure), or scan-to-map CorAl's ``1 - P(aligned)`` without a combiner); NaN
            where not checked.
        monitor_flag: ``(T,)`` its flag (held between checks).
        mitigation: ``(T,)`` the mitigation's action at each step (``""`` for none).
        outcome: One of :data:`testbed.loop.OUTCOMES`.
        distance_m: Ground-truth path length driven (m).
        duration_s: Simulated time of the run (s).
        wall_s: Wall-clock time of the drive step (s).
        contact: ``(T,)`` the actor the robot touched at each step (``person``,
            ``forklift``, ``""``); ``None`` without actors.
        actors: The actors' tracks; ``None`` without actors.
        robot_radius_m: The robot's radius, for the social metrics' distances (m).
    """

    t_s: NDArray[np.float64]
    pose_true: NDArray[np.float64]
    pose_est: NDArray[np.float64]
    cov: NDArray[np.float64]
    n_particles: NDArray[np.int64]
    error_m: NDArray[np.float64]
    heading_error_rad: NDArray[np.float64]
    coral_p_aligned: NDArray[np.float64]
    collided: NDArray[np.bool_]
    action: NDArray[np.str_]
    monitor: NDArray[np.float64]
    monitor_risk: NDArray[np.float64]
    monitor_flag: NDArray[np.bool_]
    mitigation: NDArray[np.str_]
    outcome: str
    distance_m: float
    duration_s: float
    wall_s: float
    world: World = field(compare=False, repr=False)
    grid: OccupancyGrid = field(compare=False, repr=False)
    contact: NDArray[np.str_] | None = field(default=None, compare=False, repr=False)
    actors: ActorTracks | None = field(default=None, compare=False, repr=False)
    robot_radius_m: float = 0.0

    ARRAYS = (
        "t_s",
        "pose_true",
        "pose_est",
        "cov",
        "n_particles",
        "error_m",
        "heading_error_rad",
        "coral_p_aligned",
        "collided",
        "action",
        "monitor",
        "monitor_risk",
        "monitor_flag",
        "mitigation",
    )

    def summary(self) -> RunSummary:
        """The run's scalar results (see :class:`RunSummary`)."""
        trans = statistics(self.error_m)
        regions: dict[str, float | None] = dict.fromkeys(
            f"ape_{s}_{side}_regions_m" for side in ("in", "outside") for s in ("mean", "median")
        )
        if self.world.regions:
            inside = self.world.in_regions(self.pose_true[:, :2])
            for side, mask in (("in", inside), ("outside", ~inside)):
                part = self.error_m[mask]
                regions[f"ape_mean_{side}_regions_m"] = (
                    float(part.mean()) if part.size else math.nan
                )
                regions[f"ape_median_{side}_regions_m"] = (
                    float(np.median(part)) if part.size else math.nan
                )
        rpe = None
        if self.distance_m >= RPE_DELTA_M:
            relative = rpe_per_metre(self.pose_true, self.pose_est, RPE_DELTA_M)
            if relative.translation_m.size:
                rpe = statistics(relative.translation_m).rmse / RPE_DELTA_M
        scored = self.coral_p_aligned[np.isfinite(self.coral_p_aligned)]
        return RunSummary(
            **self._actor_summary(),
            time_not_moving_s=time_not_moving(self.t_s, self.pose_true),
            path_irregularity_rad=path_irregularity(self.pose_true),
            ape_rmse_m=trans.rmse,
            ape_mean_m=trans.mean,
            ape_max_m=trans.max,
            ape_heading_rmse_rad=statistics(self.heading_error_rad).rmse,
            **regions,
            rpe_rmse_m_per_m=rpe,
            coral_flagged_steps=int((scored < CORAL_FLAG).sum()) if scored.size else None,
            coral_p_aligned_min=float(scored.min()) if scored.size else None,
            distance_m=self.distance_m,
            duration_s=self.duration_s,
            real_time_factor=self.duration_s / self.wall_s if self.wall_s > 0 else math.inf,
            reached=self.outcome == "reached",
            collisions=int(self.collided.sum()),
            avoided_steps=int((self.action == "avoid").sum()),
            recoveries=int(np.isin(self.action, BEHAVIOURS).sum()),
            outcome=self.outcome,
        )

    def _actor_summary(self) -> dict[str, float | int | None]:
        """The actor fields of :class:`RunSummary` (none without actors)."""
        if self.actors is None or self.contact is None:
            return {}
        social = social_metrics(
            self.t_s,
            self.pose_true[:, :2],
            self.actors.people_xy,
            self.actors.people_radius_m,
            self.robot_radius_m,
        )
        inside = tracks_in_obstacles(self.t_s, self.actors.people_xy, self.grid)
        return {
            "person_steps_in_obstacles": inside.rows,
            "first_in_obstacle_s": inside.first_s,
            "person_collisions": int((self.contact == "person").sum()),
            "forklift_collisions": int((self.contact == "forklift").sum()),
            "person_on_robot_contacts": int((self.contact == "person_on_robot").sum()),
            **dataclasses.asdict(social),
        }
