"""The actors of a spec's ``actors:`` section, built once for the runner and the gym.

:func:`build_actors` gives the social-force :class:`~testbed.sim.actors.Crowd` (simulated
people and forklifts), the :class:`~testbed.sim.replay.ReplayedTracks` (real people from
files), or, when a spec has both replayed people and forklifts, an :class:`ActorSet` that
steps both and joins their frames (the replay's people first).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from testbed.sim.actor_config import ActorsSpec
from testbed.sim.actors import Actors, Crowd
from testbed.sim.records import ActorFrame
from testbed.sim.replay import ReplayedTracks
from worlds.grid import OccupancyGrid
from worlds.world import World


class ActorSet:
    """Several :class:`~testbed.sim.actors.Actors` moved together; their people and
    forklifts are concatenated in the order given."""

    def __init__(self, members: list[Actors]) -> None:
        self.members = members
        self._frame: ActorFrame | None = None

    @property
    def frame(self) -> ActorFrame:
        if self._frame is None:
            raise RuntimeError("call ActorSet.reset before reading its frame")
        return self._frame

    def reset(self, robot_xy: NDArray[np.float64], seed: int | None = None) -> ActorFrame:
        self._frame = _join([m.reset(robot_xy, seed) for m in self.members])
        return self._frame

    def step(
        self, dt_s: float, robot_xy: NDArray[np.float64], robot_vel: NDArray[np.float64]
    ) -> ActorFrame:
        self._frame = _join([m.step(dt_s, robot_xy, robot_vel) for m in self.members])
        return self._frame


def _join(frames: list[ActorFrame]) -> ActorFrame:
    return ActorFrame(
        people_xy=np.concatenate([f.people_xy for f in frames]),
        people_vel=np.concatenate([f.people_vel for f in frames]),
        people_radius_m=np.concatenate([f.people_radius_m for f in frames]),
        forklifts=np.concatenate([f.forklifts for f in frames]),
    )


def build_actors(
    spec: ActorsSpec,
    world: World,
    grid: OccupancyGrid,
    seed: int = 0,
    robot_radius_m: float = 0.0,
    source: str | None = None,
) -> Actors | None:
    """The actors ``spec`` asks for in ``world`` (``None`` without any).

    Raises:
        InputError: What :class:`~testbed.sim.actors.Crowd` or
            :class:`~testbed.sim.replay.ReplayedTracks` reject.
    """
    members: list[Actors] = []
    if spec.replay:
        members.append(ReplayedTracks(spec, world, grid, source))
    if spec.simulated:
        members.append(Crowd(spec, world, grid, seed, robot_radius_m, source))
    if len(members) > 1:
        return ActorSet(members)
    return members[0] if members else None
