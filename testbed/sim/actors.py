"""Moving actors: people driven by the social-force model and forklifts on fixed ways.

:class:`Crowd` is what :class:`~testbed.sim.simulator.Simulator` steps when a spec has
``actors:`` (:class:`~testbed.sim.actor_config.ActorsSpec`). Each control period it

1. advances every person's waypoint on arrival (``reverse``, ``loop`` or ``respawn`` at a
   way's end),
2. sums the forces of :mod:`testbed.sim.social_force` (desired, other people, the robot
   when people see it, forklifts, the nearest obstacle from the map's distance field,
   the group) and integrates them with explicit Euler sub-steps (pedsim's ``Tagent::move``:
   ``v += h a``, ``|v| <= v0``, ``p += h v``),
3. keeps every disc out of the obstacles and out of the robot (a body cannot walk through
   a wall or a robot: a person the forces failed to keep off is put back at contact along
   the distance field's gradient), and
4. drives the forklifts along their ways at their speed, yielding to nobody.

Steps 1-3 of a whole control period run compiled with numba (:func:`crowd_step`: loops
over people and pairs, ``O(P^2)``, fine to a few hundred); placement and the forklifts are
numpy. The only randomness is one :class:`numpy.random.Generator` seeded from the run seed
(:data:`ACTOR_STREAM_KEY`): the same seed gives the same tracks.

Other actors plug in through the :class:`Actors` protocol: an object whose ``reset`` and
``step`` return :class:`~testbed.sim.records.ActorFrame` s, such as the replayed real
people of :class:`~testbed.sim.replay.ReplayedTracks`.
"""

from __future__ import annotations

import math
from typing import Protocol

import numba
import numpy as np
from numpy.typing import NDArray

from testbed.sim.actor_config import ActorsSpec
from testbed.sim.records import ActorFrame
from testbed.sim.social_force import (
    ForceConstants,
    crowd_substep,
    field_values,
    grid_transform,
)
from worlds.distances import segment_box_distance
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.world import World

# Spawn key of the actors' random stream: the simulator's streams are keys 0 and 1 and the
# localiser's key 2 (testbed.experiments.runner.MCL_STREAM_KEY).
ACTOR_STREAM_KEY = 3

# A person is kept this many map cells farther from the nearest occupied cell centre than
# its radius: the distance field measures to cell centres, so the wall's surface may be up
# to a cell's diagonal nearer than it says.
WALL_MARGIN_CELLS = 1.5

# Placement: candidate positions drawn per round, and rounds before giving up.
_PLACEMENT_ROUNDS = 200
# People of one group start within this of their leader, along and across the way (m).
_GROUP_SPREAD_M = 1.0
# A person walking alone starts within this of a random point of its way (m).
_SINGLE_SPREAD_M = 0.2


# What happens at a way's end, as :func:`advance_waypoints` takes it.
_AT_END = {"reverse": 0, "loop": 1, "respawn": 2}


class Actors(Protocol):
    """Anything the simulator can move through the world each step."""

    def reset(self, robot_xy: NDArray[np.float64], seed: int | None = None) -> ActorFrame:
        """Place the actors for a new run (the robot starts at ``robot_xy``)."""
        ...

    def step(
        self, dt_s: float, robot_xy: NDArray[np.float64], robot_vel: NDArray[np.float64]
    ) -> ActorFrame:
        """Move the actors on by ``dt_s`` with the robot at ``robot_xy`` moving at
        ``robot_vel`` (world frame)."""
        ...

    @property
    def frame(self) -> ActorFrame:
        """Where they are now."""
        ...


def actor_rng(seed: int) -> np.random.Generator:
    """The actors' random stream of a run seed (see :data:`ACTOR_STREAM_KEY`)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(ACTOR_STREAM_KEY,)))


def resolve_ways(spec: ActorsSpec, world: World, source: str | None = None) -> list[np.ndarray]:
    """The ways of ``spec`` as ``(K, 2)`` waypoint arrays: ``paths``, then ``routes`` (all
    of the world's routes when neither is given).

    Raises:
        InputError: An unknown route, a world without routes to fall back on, or a way
            that passes closer to an obstacle than a person's radius (the segments of a
            ``loop`` way include the one back to its start).
    """
    ways = [np.array(p, dtype=float) for p in spec.paths]
    names = spec.routes if (spec.paths or spec.routes) else tuple(world.routes)
    for name in names:
        if name not in world.routes:
            raise InputError(
                f"unknown route {name!r}; the world has {', '.join(world.routes) or 'none'}",
                source=source,
                field="actors.routes",
            )
        ways.append(world.route_poses(name)[:, :2])
    if not ways:
        raise InputError(
            f"world {world.name!r} has no routes for the actors to walk",
            source=source,
            field="actors.paths",
            hint="give actors.paths as waypoint lists",
        )
    labels = [f"actors.paths.{i}" for i in range(len(spec.paths))] + [
        f"actors.routes ({n})" for n in names
    ]
    boxes = world.box_array()
    x0, y0, x1, y1 = world.bounds
    for way, label in zip(ways, labels, strict=True):
        outside = (way[:, 0] < x0) | (way[:, 0] > x1) | (way[:, 1] < y0) | (way[:, 1] > y1)
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            raise InputError(
                f"waypoint {k} ({way[k, 0]:g}, {way[k, 1]:g}) lies outside the world's bounds",
                source=source,
                field=label,
            )
        closed = np.vstack([way, way[:1]]) if spec.at_end == "loop" else way
        if len(boxes) == 0:
            continue
        gap = segment_box_distance(np.stack([closed[:-1], closed[1:]], axis=1), boxes).min(axis=1)
        tight = np.flatnonzero(gap < spec.radius_m)
        if tight.size:
            k = int(tight[0])
            what = "through" if gap[k] == 0.0 else f"{gap[k]:.2f} m from"
            raise InputError(
                f"the segment from waypoint {k} to {(k + 1) % len(way)} runs {what} an "
                f"obstacle (a person needs {spec.radius_m} m)",
                source=source,
                field=label,
                hint="move the waypoints into free space or add one around the obstacle",
            )
    return ways


class Crowd:
    """People and forklifts moving along ways (see the module docstring).

    Args:
        spec: The ``actors:`` section.
        world: The world (its routes, bounds and boxes).
        grid: The map whose distance field pushes people off the obstacles.
        seed: Run seed of the actors' stream (:func:`actor_rng`).
        robot_radius_m: The robot's radius: people are kept off its disc.
        source: The spec's file, for error messages.
    """

    def __init__(
        self,
        spec: ActorsSpec,
        world: World,
        grid: OccupancyGrid,
        seed: int = 0,
        robot_radius_m: float = 0.0,
        source: str | None = None,
    ) -> None:
        self.spec = spec
        self.robot_radius_m = robot_radius_m
        self.world = world
        self.grid = grid
        self._source = source
        ways = resolve_ways(spec, world, source)
        kmax = max(len(w) for w in ways)
        self._ways = np.full((len(ways), kmax, 2), np.nan)
        self._way_len = np.array([len(w) for w in ways])
        for i, w in enumerate(ways):
            self._ways[i, : len(w)] = w
        free_m2 = float(grid.free.sum()) * grid.resolution_m**2
        self.n_people = spec.people or round(spec.density_per_m2 * free_m2)
        self._rng = actor_rng(seed)
        # The distance field and its gradient, read at the nearest cell.
        dist = np.array(grid.distance_field, dtype=float)
        dist[~np.isfinite(dist)] = 1e6
        gy, gx = np.gradient(dist, grid.resolution_m)
        self._margin_m = WALL_MARGIN_CELLS * grid.resolution_m
        to_grid = grid_transform(grid.origin, grid.resolution_m)
        self._walls = (dist, np.stack([gx, gy], axis=-1), to_grid, self._margin_m)
        self._constants = ForceConstants.of(spec.social_force)
        self._frame: ActorFrame | None = None
        self._forklift_way = np.arange(spec.forklifts) % len(ways)
        self._forklift_size = np.tile(
            [spec.forklift_length_m, spec.forklift_width_m], (spec.forklifts, 1)
        )
        self._check_forklift_ways(ways)

    def _check_forklift_ways(self, ways: list[np.ndarray]) -> None:
        if self.spec.forklifts == 0 or len(self.world.obstacles) == 0:
            return
        half = self.spec.forklift_width_m / 2.0
        for k in np.unique(self._forklift_way):
            w = ways[k]
            gap = segment_box_distance(np.stack([w[:-1], w[1:]], axis=1), self.world.box_array())
            if gap.min() < half:
                raise InputError(
                    f"way {k} passes {gap.min():.2f} m from an obstacle, too close for a "
                    f"forklift {self.spec.forklift_width_m} m wide",
                    source=self._source,
                    field="actors.forklift_width_m",
                    hint="use narrower forklifts or wider ways",
                )

    # ------------------------------------------------------------------ the protocol

    @property
    def frame(self) -> ActorFrame:
        if self._frame is None:
            raise RuntimeError("call Crowd.reset before reading its frame")
        return self._frame

    def reset(self, robot_xy: NDArray[np.float64], seed: int | None = None) -> ActorFrame:
        """Place everybody: people at random points of their ways (groups together), never
        in an obstacle, on another person or within ``start_clearance_m`` of the robot;
        forklifts spread along theirs."""
        if seed is not None:
            self._rng = actor_rng(seed)
        spec, rng = self.spec, self._rng
        n = self.n_people
        group_of = np.arange(n) // spec.group_size
        self._group = np.where(spec.group_size > 1, group_of, -1)
        self._way = group_of % len(self._ways)
        self._radius = np.full(n, spec.radius_m)
        # One desired speed per group: people who walk together walk at one pace.
        n_groups = int(group_of.max(initial=-1)) + 1
        speeds = rng.normal(spec.speed_mean_mps, spec.speed_std_mps, n_groups)
        self._speed = np.maximum(speeds, spec.min_speed_mps)[group_of]
        # One direction per group along its way (+1 forward).
        group_dir = rng.choice([-1, 1], size=max(n_groups, 1))
        walk_back = spec.at_end == "reverse" and spec.start_at == "random"
        self._dir = group_dir[group_of] if walk_back else np.ones(n, dtype=int)
        self._pos, self._target = self._place(np.asarray(robot_xy, dtype=float), group_of)
        self._vel = np.zeros((n, 2))
        self._forklift_s = self._spread_forklifts()
        self._forklift_dir = np.ones(spec.forklifts)
        self._frame = self._make_frame()
        return self._frame

    def step(
        self, dt_s: float, robot_xy: NDArray[np.float64], robot_vel: NDArray[np.float64]
    ) -> ActorFrame:
        """Move everybody on by ``dt_s`` (sub-steps of at most ``max_substep_s``): the
        forklifts first (they heed nobody), then the people among them, compiled."""
        robot_xy = np.asarray(robot_xy, dtype=float)
        robot_vel = np.asarray(robot_vel, dtype=float)
        n_sub = max(1, int(np.ceil(dt_s / self.spec.social_force.max_substep_s - 1e-9)))
        h = dt_s / n_sub
        boxes = np.empty((n_sub, self.spec.forklifts, 5))
        for k in range(n_sub):
            self._move_forklifts(h)
            boxes[k] = self._forklift_boxes()
        if self.n_people:
            spec = self.spec
            self._pos, self._vel, self._target, self._dir = crowd_step(
                h,
                (self._pos, self._vel, self._target, self._dir),
                (self._speed, self._radius, self._group, self._way),
                (self._ways, self._way_len, _AT_END[spec.at_end]),
                (spec.social_force.waypoint_radius_m, spec.start_clearance_m),
                (boxes, spec.forklift_speed_mps),
                (robot_xy, robot_vel, float(self.robot_radius_m), spec.see_robot),
                self._walls,
                self._constants,
            )
        self._frame = self._make_frame()
        return self._frame

    def _place(
        self, robot_xy: NDArray[np.float64], group_of: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Positions and next-waypoint indices: rounds of vectorised rejection sampling."""
        n, spec = self.n_people, self.spec
        pos = np.zeros((n, 2))
        target = np.zeros(n, dtype=int)
        todo = np.ones(n, dtype=bool)
        for _ in range(_PLACEMENT_ROUNDS):
            if not todo.any():
                return pos, target
            idx = np.flatnonzero(todo)
            # The group's leader's point on the way, the members scattered about it.
            lead_u = self._rng.random(int(group_of.max(initial=0)) + 1)
            if spec.start_at == "first":
                lead_u[:] = 0.0
            xy, seg = self._point_on_way(self._way[idx], lead_u[group_of[idx]])
            xy = xy + self._rng.uniform(-1, 1, (len(idx), 2)) * self._spread()
            pos[idx] = xy
            forward = self._dir[idx] > 0
            target[idx] = np.where(forward, seg + 1, seg)
            dist, _ = field_values(pos, *self._walls[:3])
            ok = dist >= self._radius + self._margin_m
            ok &= np.hypot(*(pos - robot_xy).T) >= spec.start_clearance_m + self._radius
            gap = np.hypot(*(pos[:, None] - pos[None, :]).transpose(2, 0, 1))
            clash = (gap < 2 * spec.radius_m) & np.triu(np.ones((n, n), dtype=bool), 1)
            clash &= (~todo)[:, None] | todo[None, :]  # keep the placed, move the later
            ok &= ~clash.any(axis=0)
            todo = ~ok
        raise InputError(
            f"could not place {n} people of radius {spec.radius_m} m on the ways clear of "
            "the obstacles, each other and the robot's start",
            source=self._source,
            field="actors.people" if spec.people else "actors.density_per_m2",
            hint="place fewer people or give longer ways",
        )

    def _spread(self) -> float:
        """How far (m) a person starts from its point on the way, along x and y."""
        if self.spec.group_size > 1:
            return _GROUP_SPREAD_M
        return 0.0 if self.spec.start_at == "first" else _SINGLE_SPREAD_M

    def _point_on_way(
        self, way: NDArray[np.int64], u: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Points at arc-length fractions ``u`` of ways, and their segment index."""
        w = self._ways[way]  # (M, K, 2)
        seg_len = np.nan_to_num(np.hypot(*np.diff(w, axis=1).transpose(2, 0, 1)))
        cum = np.cumsum(seg_len, axis=1)
        s = u * cum[:, -1]
        seg = np.minimum((cum < s[:, None]).sum(axis=1), self._way_len[way] - 2)
        start = cum[np.arange(len(way)), seg] - seg_len[np.arange(len(way)), seg]
        frac = (s - start) / np.maximum(seg_len[np.arange(len(way)), seg], 1e-12)
        a, b = w[np.arange(len(way)), seg], w[np.arange(len(way)), seg + 1]
        return a + frac[:, None] * (b - a), seg

    # ------------------------------------------------------------------ forklifts

    def _spread_forklifts(self) -> NDArray[np.float64]:
        """Arc-length positions along the ways, evenly spread with a random offset."""
        f = self.spec.forklifts
        return (np.arange(f) + self._rng.random(f)) / max(f, 1)

    def _move_forklifts(self, h: float) -> None:
        if self.spec.forklifts == 0:
            return
        length = self._way_length(self._forklift_way)
        ds = self.spec.forklift_speed_mps * h / length
        s = self._forklift_s + self._forklift_dir * ds
        if self.spec.at_end == "reverse":
            flip = (s > 1.0) | (s < 0.0)
            self._forklift_dir = np.where(flip, -self._forklift_dir, self._forklift_dir)
            s = np.where(s > 1.0, 2.0 - s, np.where(s < 0.0, -s, s))
        else:
            s = np.mod(s, 1.0)
        self._forklift_s = s

    def _way_length(self, way: NDArray[np.int64]) -> NDArray[np.float64]:
        w = self._ways[way]
        return np.nansum(np.hypot(*np.diff(w, axis=1).transpose(2, 0, 1)), axis=1)

    def _forklift_boxes(self) -> NDArray[np.float64]:
        """``(F, 5)`` footprints, each facing its direction of travel."""
        if self.spec.forklifts == 0:
            return np.zeros((0, 5))
        xy, seg = self._point_on_way(self._forklift_way, self._forklift_s)
        w = self._ways[self._forklift_way]
        d = w[np.arange(len(seg)), seg + 1] - w[np.arange(len(seg)), seg]
        yaw = np.arctan2(d[:, 1], d[:, 0]) + np.where(self._forklift_dir < 0, np.pi, 0.0)
        return np.column_stack([xy, yaw, self._forklift_size])

    def _make_frame(self) -> ActorFrame:
        return ActorFrame(
            people_xy=self._pos.copy(),
            people_vel=self._vel.copy(),
            people_radius_m=self._radius.copy(),
            forklifts=self._forklift_boxes(),
        )


@numba.njit(cache=True)
def advance_waypoints(people, way, ways, way_len, robot_xy, at_end, radius_m, clearance_m):
    """Arrivals move on to their next waypoint, or at their way's end turn back
    (``at_end`` 0), wrap to the first (1) or respawn at the first unless the robot stands
    within ``clearance_m`` of it (2, then on to the second).

    Args:
        people: ``(pos, vel, target, direction)``: ``(P, 2)`` centres and velocities,
            ``(P,)`` next-waypoint indices and walking directions (+1, -1).
        way: ``(P,)`` each person's way; ``ways``: ``(W, K, 2)`` waypoints (NaN-padded),
            ``way_len``: ``(W,)`` their counts.
        robot_xy: ``(2,)`` the robot.
        at_end: The mode code above.
        radius_m: A waypoint is reached this close.
        clearance_m: A source this close to the robot spawns nobody.

    Returns:
        New ``(pos, vel, target, direction)``.
    """
    pos, vel, target, direction = people
    pos, vel, target, direction = pos.copy(), vel.copy(), target.copy(), direction.copy()
    for i in range(len(pos)):
        w, k = way[i], target[i]
        if not math.hypot(ways[w, k, 0] - pos[i, 0], ways[w, k, 1] - pos[i, 1]) < radius_m:
            continue
        nxt = k + direction[i]
        if 0 <= nxt < way_len[w]:
            target[i] = nxt
        elif at_end == 0:
            direction[i] = -direction[i]
            target[i] = k + direction[i]
        elif at_end == 1:
            target[i] = 0
        elif math.hypot(ways[w, 0, 0] - robot_xy[0], ways[w, 0, 1] - robot_xy[1]) > clearance_m:
            pos[i, 0], pos[i, 1] = ways[w, 0, 0], ways[w, 0, 1]
            vel[i, 0] = vel[i, 1] = 0.0
            target[i] = 1
    return pos, vel, target, direction


@numba.njit(cache=True)
def crowd_step(h, state, people, ways, arrival, forklifts, robot, walls, c):
    """The people's sub-steps of one control period: per sub-step, arrivals move on
    (:func:`advance_waypoints`), then :func:`~testbed.sim.social_force.crowd_substep`.

    Args:
        h: The sub-step (s).
        state: ``(pos, vel, target, direction)`` (see :func:`advance_waypoints`).
        people: ``(speed, radius, group, way)``: ``(P,)`` desired speeds, radii, group ids
            (-1: none) and ways.
        ways: ``(ways, way_len, at_end)`` of :func:`advance_waypoints`.
        arrival: ``(waypoint radius, start clearance)`` (m).
        forklifts: ``(boxes, speed)``: ``(S, F, 5)`` footprints after each of the ``S``
            sub-steps, and their speed (m/s) along their yaw.
        robot: ``(xy, vel, radius, seen)``: ``(2,)`` position and velocity, its radius, and
            whether people react to it.
        walls, c: As :func:`~testbed.sim.social_force.crowd_substep` takes them.

    Returns:
        The new ``state``.
    """
    pos, vel, target, direction = state
    speed, radius, group, way = people
    all_ways, way_len, at_end = ways
    boxes_seq, forklift_speed = forklifts
    robot_xy, robot_vel, robot_r, seen = robot
    n_extra = (1 if seen else 0) + boxes_seq.shape[1]
    extra_pos, extra_vel = np.empty((n_extra, 2)), np.empty((n_extra, 2))
    if seen:
        extra_pos[0], extra_vel[0] = robot_xy, robot_vel
    goal = np.empty_like(pos)
    for k in range(len(boxes_seq)):
        pos, vel, target, direction = advance_waypoints(
            (pos, vel, target, direction), way, all_ways, way_len, robot_xy, at_end, *arrival
        )
        for i in range(len(pos)):
            goal[i] = all_ways[way[i], target[i]]
        boxes = boxes_seq[k]
        for f in range(len(boxes)):
            j = n_extra - len(boxes) + f
            extra_pos[j, 0], extra_pos[j, 1] = boxes[f, 0], boxes[f, 1]
            extra_vel[j, 0] = math.cos(boxes[f, 2]) * forklift_speed
            extra_vel[j, 1] = math.sin(boxes[f, 2]) * forklift_speed
        pos, vel = crowd_substep(
            h,
            (pos, vel, goal, speed, radius, group),
            extra_pos,
            extra_vel,
            boxes,
            walls,
            (robot_xy[0], robot_xy[1], robot_r),
            c,
        )
    return pos, vel, target, direction
