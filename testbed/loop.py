"""The one closed loop: simulator step -> odometry -> localiser -> estimate.

:class:`ClosedLoop` is what the experiment runner and the Gymnasium environment both
step. Each :meth:`ClosedLoop.step` holds a velocity command for one control period,
takes the new scan, hands the odometry and the scan to the localiser, and returns a
:class:`LoopStep` with the true pose, the estimate and its covariance. Between localiser
updates (gated by distance and turn, as nav2 AMCL's ``update_min_d`` / ``update_min_a``)
the estimate is the last update's mean carried forward by the odometry since then, as
nav2 publishes it through the map -> odom transform; the covariance is the localiser's,
not propagated. Without a localiser the estimate is the true pose (ground truth).

:func:`follow_path` drives a loop along a path with a :class:`PurePursuit` follower on
the estimate, optionally through local avoidance on the live scan
(:mod:`testbed.control.local_controller`) and with recovery behaviours when no progress is
made (:mod:`testbed.control.recoveries`), until the goal, a collision, the recoveries
running out (``aborted``), being stuck without recoveries, or the step limit.
:meth:`ClosedLoop.inject` adds particles around the estimate mid-run (the ``relocalise``
mitigation, :mod:`testbed.control.mitigation`); :meth:`ClosedLoop.relocalise` restarts
the localiser there.

Frames: true poses and estimates are world (= map) frame; odometry poses are in the
odometry frame, which starts at the reset pose. Units: m, rad, s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from testbed.localisation.protocol import CarriedEstimate, Localiser
from testbed.sim.actor_scene import COLLISIONS
from worlds.errors import InputError
from worlds.lidar import Scan
from worlds.records import frozen_array

if TYPE_CHECKING:
    from testbed.control.local_controller import LocalController
    from testbed.control.pure_pursuit import PurePursuit
    from testbed.control.recoveries import Recoveries
    from testbed.sim.records import ActorFrame
    from testbed.sim.simulator import Simulator

# How a drive along a path ended: ``collided`` with an obstacle, ``collided_person`` and
# ``collided_forklift`` with an actor (:mod:`testbed.sim.actor_scene`).
OUTCOMES = (
    "reached",
    "collided",
    "collided_person",
    "collided_forklift",
    "stuck",
    "aborted",
    "timed_out",
)

# The covariance of ground truth.
_NO_COVARIANCE = frozen_array(np.zeros((3, 3)))


@dataclass(frozen=True, eq=False)
class LoopStep:
    """The loop's state after one control period (or after the reset).

    Args:
        t_s: Simulated time (s): ``steps * dt_s``.
        pose_true: ``(3,)`` true pose, world frame.
        odom_pose: ``(3,)`` odometry pose, odometry frame.
        scan: The scan taken at ``pose_true``.
        estimate: ``(3,)`` the localiser's estimate carried forward by odometry.
        cov: ``(3, 3)`` the localiser's covariance (zeros for ground truth).
        collided: The command was blocked by an obstacle or an actor (the robot did not
            move), or a forklift ran into the robot.
        contact: The actor touched (``person``, ``forklift``, ``person_on_robot``: see
            :class:`~testbed.sim.records.StepResult`; ``""`` for none or a wall).
        actors: Where the actors were after the step (``None`` without actors).
    """

    t_s: float
    pose_true: NDArray[np.float64]
    odom_pose: NDArray[np.float64]
    scan: Scan
    estimate: NDArray[np.float64]
    cov: NDArray[np.float64]
    collided: bool
    contact: str = ""
    actors: ActorFrame | None = None


class ClosedLoop:
    """A simulator and a localiser stepped together.

    Args:
        sim: The simulator (it owns the lidar, odometry and collision models).
        dt_s: Control period (s); each step holds its command this long.
        localiser: Any :class:`~testbed.localisation.protocol.Localiser`; ``None`` reports
            the true pose.
    """

    def __init__(self, sim: Simulator, dt_s: float, localiser: Localiser | None = None) -> None:
        self.sim = sim
        self.dt_s = dt_s
        self.localiser = localiser
        self._steps = 0
        self._carried = None if localiser is None else CarriedEstimate(localiser)

    def reset(self, start: ArrayLike, init_cov: ArrayLike, seed: int | None = None) -> LoopStep:
        """Place the robot at ``start``, start the localiser there, take the first scan.

        Args:
            start: ``(3,)`` world pose.
            init_cov: ``(3, 3)`` the localiser's initial covariance around ``start``.
            seed: When given, restart the simulator's noise streams from it.
        """
        self._steps = 0
        pose = frozen_array(self.sim.reset(start, seed=seed))
        if self.localiser is not None:
            self.localiser.reset(start, init_cov)
        # The first estimate is read whatever the first update returns.
        return self._localise(pose, frozen_array(self.sim.odom_pose), False, "", first=True)

    def relocalise(self, pose: ArrayLike, cov: ArrayLike) -> None:
        """Restart the localiser around ``pose`` with ``cov`` mid-run (a mitigation); the
        estimate is ``pose`` until the localiser's next update.

        Args:
            pose: ``(3,)`` world pose, usually the current estimate.
            cov: ``(3, 3)`` covariance of the fresh particle cloud.
        """
        if self._carried is None:
            return
        self.localiser.reset(pose, cov)
        self._carried.anchor(pose, cov, self.sim.odom_pose)

    def inject(self, pose: ArrayLike, cov: ArrayLike, count: int, share: float) -> None:
        """Add ``count`` hypotheses around ``pose`` with ``cov`` carrying ``share`` of the
        weight, keeping the current ones (``inject_gaussian`` of a particle filter, e.g.
        :meth:`~testbed.localisation.mcl.MonteCarloLocalizer.inject_gaussian`); a localiser
        without it is restarted around ``pose`` (:meth:`relocalise`). The estimate is
        unchanged until the localiser's next update.

        Args:
            pose: ``(3,)`` world pose, usually the current estimate.
            cov: ``(3, 3)`` covariance of the added particles.
            count: Particles to add.
            share: Their total weight, in ``(0, 1)``.
        """
        inject = getattr(self.localiser, "inject_gaussian", None)
        if inject is None:
            self.relocalise(pose, cov)
            return
        inject(pose, cov, count, share)

    def step(self, v_mps: float, w_radps: float) -> LoopStep:
        """Hold ``(v, w)`` for one period, scan, localise."""
        result = self.sim.step(v_mps, w_radps, self.dt_s)
        self._steps += 1
        return self._localise(
            result.pose_true, result.odom_pose, result.collided, result.contact, first=False
        )

    def _localise(
        self,
        pose: NDArray[np.float64],
        odom: NDArray[np.float64],
        collided: bool,
        contact: str,
        first: bool,
    ) -> LoopStep:
        scan = self.sim.scan(self._steps * self.dt_s)
        if self._carried is None:
            estimate, cov = pose, _NO_COVARIANCE
        else:
            estimate, cov = self._carried.step(odom, scan, first)
        t_s = self._steps * self.dt_s
        return LoopStep(t_s, pose, odom, scan, estimate, cov, collided, contact, self.sim.actors)


def follow_path(
    loop: ClosedLoop,
    follower: PurePursuit,
    first: LoopStep,
    max_steps: int,
    on_step: Callable[[LoopStep], None] | None = None,
    stop_on_collision: bool = True,
    *,
    avoidance: LocalController | None = None,
    recoveries: Recoveries | None = None,
    replan: Callable[[NDArray[np.float64]], None] | None = None,
    speed_scale: Callable[[], float] | None = None,
    on_action: Callable[[str], None] | None = None,
) -> str:
    """Drive ``loop`` with ``follower`` steering on the estimate, from step ``first``.

    Each step the follower's command (through ``avoidance``, which checks it against the
    current scan, when given) is scaled by ``speed_scale()`` and sent. When the follower
    reports no progress, ``recoveries`` runs its next behaviour (see
    :mod:`testbed.control.recoveries`) and following resumes; without it, or once its
    retries are spent, the drive ends.

    Args:
        loop: A loop that has been reset (``first`` is what the reset returned).
        follower: Follows its path; it never sees the true pose.
        first: The state to start from.
        max_steps: Control steps before the drive times out.
        on_step: Called with every new step (not with ``first``).
        stop_on_collision: End at the first blocked step; otherwise keep driving (a
            robot pressed against a wall then ends stuck or aborted).
        avoidance: Local obstacle avoidance wrapping ``follower``; ``None`` sends the
            follower's command as it is.
        recoveries: The recovery round robin; ``None`` ends the drive ``stuck``.
        replan: ``replan(estimate)`` for the ``clear_replan`` behaviour; by default the
            follower rejoins its remaining path from the estimate.
        speed_scale: Factor in ``[0, 1]`` on each command (same arc, slower).
        on_action: Called with ``avoid`` when the avoidance changed the command and with
            a behaviour's name when a recovery starts (before that step's ``on_step``).

    Returns:
        The outcome, one of :data:`OUTCOMES`.
    """
    state = first
    pending: list[tuple[float, float]] = []
    steps = 0
    while steps < max_steps:
        if pending:
            v, w = pending.pop(0)
            if recoveries is not None and recoveries.blocked(v, state.scan, *_window(avoidance)):
                pending.clear()
                v, w = 0.0, 0.0
            if not pending:
                follower.restart_stuck_timer()
                recoveries.finished(follower.progress_m)
        else:
            if avoidance is not None:
                local = avoidance.command(state.estimate, state.t_s, state.scan, state.odom_pose)
                cmd = local.command
                if local.avoided and on_action is not None:
                    on_action("avoid")
            else:
                cmd = follower.command(state.estimate, state.t_s)
            if cmd.done:
                return "reached"
            if cmd.stuck:
                if recoveries is None or recoveries.config.max_retries == 0:
                    return "stuck"
                if recoveries.exhausted:
                    return "aborted"
                name = recoveries.start()
                if on_action is not None:
                    on_action(name)
                if name == "clear_replan":
                    if avoidance is not None:
                        avoidance.clear()
                    (replan or _rejoin(follower))(state.estimate)
                pending = recoveries.commands(name)
                continue
            if recoveries is not None:
                recoveries.progress(follower.progress_m)
            v, w = cmd.v_mps, cmd.w_radps
        if speed_scale is not None:
            scale = speed_scale()
            v, w = v * scale, w * scale
        state = loop.step(v, w)
        steps += 1
        if on_step is not None:
            on_step(state)
        if state.collided and stop_on_collision:
            return f"collided_{state.contact}" if state.contact in COLLISIONS else "collided"
    return "timed_out"


def _window(avoidance: LocalController | None) -> tuple[float, float]:
    """The local costmap's window and resolution (the defaults without avoidance)."""
    from testbed.control.local_controller import AvoidanceConfig

    cfg = AvoidanceConfig() if avoidance is None else avoidance.config
    return cfg.window_m, cfg.resolution_m


def _rejoin(follower: PurePursuit) -> Callable[[NDArray[np.float64]], None]:
    """The default replan: from the estimate straight to the remaining path, then along it."""

    def replan(estimate: NDArray[np.float64]) -> None:
        try:  # a path already at its end has nothing to rejoin
            follower.set_path(np.vstack([estimate[:2], follower.remaining_path()]))
        except InputError:
            return

    return replan
