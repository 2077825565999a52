"""Where a job drives on any map: the start/goal pairs of a comparison and the automatic tour.

A comparison's ``pairs`` (:data:`PairsField`) are one of:

* ``None``: all the world's pairs (a generated world's, or a map's places file's);
* indices into the world's pairs, ``(0, 2)``;
* ``"random:N"``: ``N`` pairs sampled in the robot's free space with ``places.seed``
  (:func:`worlds.places.sample_pairs`; both ends in the largest connected region where the
  robot's disc of ``robot.planning_radius_m`` touches no occupied or unknown cell, at least
  ``places.min_separation_m`` apart);
* explicit poses, ``(((x, y[, yaw]), (x, y[, yaw])), ...)``: what ``--start``/``--goal``
  give, each point checked against the map (outside, occupied, unknown, too close).

:func:`resolve_pairs` turns any of them into named start/goal poses. :func:`tour_path`
gives a map without routes a route to drive (``testbed drive``, the alignability study):
the map's most open spot, then ``places.tour_points - 1`` places spread over the free space
within ``places.tour_radius_m`` of it (farthest-point order), joined by shortest paths on
the planner's grid (:func:`planners.grid_plan`) and shortened (:func:`planners.planning.
refine_path`). Both are deterministic.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planners import CostGrid, grid_plan
from planners.planning import refine_path
from testbed.experiments.spec import PlacesSpec
from worlds.config import Real
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.places import check_point, open_spot, robot_region, sample_pairs
from worlds.world import World

# An explicit point: (x, y) or (x, y, yaw), world frame (m, rad).
Point = tuple[Real, Real] | tuple[Real, Real, Real]
# What a spec's ``pairs`` may hold (see the module docstring).
PairsField = tuple[int, ...] | str | tuple[tuple[Point, Point], ...] | None
RANDOM_PAIRS = re.compile(r"random:([1-9][0-9]*)")
# The tour's candidate places: every this many cells of the robot's region, per axis.
TOUR_STRIDE_CELLS = 4


@dataclass(frozen=True)
class StartGoal:
    """One resolved pair: its name and ``(3,)`` start and goal poses (world frame)."""

    name: str
    start: NDArray[np.float64]
    goal: NDArray[np.float64]


def check_pairs_text(value: str) -> str:
    """Accept ``random:N`` (N >= 1); a ``ValueError`` for anything else."""
    if not RANDOM_PAIRS.fullmatch(value):
        raise ValueError("expected random:N (e.g. random:4) or a list of indices")
    return value


def resolve_pairs(
    pairs: PairsField, world: World, grid: OccupancyGrid, clearance_m: float, places: PlacesSpec
) -> tuple[StartGoal, ...]:
    """The comparison's start/goal poses.

    Args:
        pairs: The spec's ``pairs`` (see the module docstring).
        world: The world, for its own pairs.
        grid: The robot's map, for sampling and checking points.
        clearance_m: The robot's planning radius (m).
        places: Seed and minimum separation of sampled pairs.

    Raises:
        InputError: Naming ``pairs`` (no pairs, an index out of range, too few pairs that
            far apart) or ``start``/``goal`` (a point outside the map, in occupied or
            unknown space, or closer to either than ``clearance_m``).
    """
    if isinstance(pairs, str):
        n = int(check_pairs_text(pairs).partition(":")[2])
        poses = sample_pairs(grid, n, clearance_m, places.min_separation_m, places.seed)
        return tuple(StartGoal(f"s{k}->g{k}", p[0], p[1]) for k, p in enumerate(poses))
    if pairs and not isinstance(pairs[0], int):
        out = []
        for k, (start, goal) in enumerate(pairs):
            for name, point in (("start", start), ("goal", goal)):
                check_point(grid, point, name, clearance_m)
            label = "start->goal" if len(pairs) == 1 else f"start{k}->goal{k}"
            out.append(StartGoal(label, _pose(start), _pose(goal)))
        return tuple(out)
    if not world.pairs:
        raise InputError(
            f"world {world.name!r} has no start/goal pairs",
            field="pairs",
            hint="give --pairs random:N or --start x,y --goal x,y, or a places file beside the map",
        )
    indices = tuple(range(len(world.pairs))) if pairs is None else pairs
    for i in indices:
        if not 0 <= i < len(world.pairs):
            raise InputError(
                f"pair index {i} out of range", field="pairs", hint=f"0 .. {len(world.pairs) - 1}"
            )
    out = []
    for i in indices:
        a, b = world.pairs[i]
        start, goal = world.poses([a, b])
        out.append(StartGoal(f"{a}->{b}", start, goal))
    return tuple(out)


def _pose(point: Point) -> NDArray[np.float64]:
    return np.array([*point, 0.0] if len(point) == 2 else point, dtype=float)


def tour_places(grid: OccupancyGrid, clearance_m: float, places: PlacesSpec) -> NDArray[np.float64]:
    """``(K, 2)`` the places of the automatic tour, in visiting order (world frame).

    The first is the robot's region's most open spot (:func:`~worlds.places.open_spot`);
    each next one the candidate (every :data:`TOUR_STRIDE_CELLS`-th region cell
    within ``places.tour_radius_m`` of the first) farthest from those already chosen.
    """
    region = robot_region(grid, clearance_m)
    origin = open_spot(grid, region)
    iy, ix = np.nonzero(region)
    keep = (iy % TOUR_STRIDE_CELLS == 0) & (ix % TOUR_STRIDE_CELLS == 0)
    xy = grid.cell_to_world(np.column_stack([ix[keep], iy[keep]]))
    xy = xy[np.hypot(*(xy - origin).T) <= places.tour_radius_m]
    chosen = [origin]
    nearest = np.hypot(*(xy - origin).T)
    for _ in range(min(places.tour_points - 1, len(xy))):
        k = int(np.argmax(nearest))
        chosen.append(xy[k])
        nearest = np.minimum(nearest, np.hypot(*(xy - xy[k]).T))
    return np.array(chosen)


def tour_path(grid: OccupancyGrid, clearance_m: float, places: PlacesSpec) -> NDArray[np.float64]:
    """``(K, 2)`` polyline of the automatic tour (world frame): :func:`tour_places` joined
    by shortest collision-free legs for a disc of ``clearance_m``.

    Raises:
        InputError: The map has no free space with that clearance, or room for one place.
    """
    stops = tour_places(grid, clearance_m, places)
    if len(stops) < 2:
        raise InputError(
            "the map's free space has room for no tour",
            field="places.tour_radius_m",
            hint="raise the tour radius, or give a route in a places file beside the map",
        )
    cost_grid = CostGrid.build(grid, None, 0.0, clearance_m)
    legs = []
    for a, b in itertools.pairwise(stops):
        leg = grid_plan(grid, a, b, weight=0.0, robot_radius_m=clearance_m, connectivity=8)
        short = refine_path(cost_grid, cost_grid.to_grid(leg.waypoints_xy))
        legs.append(cost_grid.to_world(short))
    # Each leg ends where the next starts: keep that point once.
    return np.vstack([leg[:-1] for leg in legs[:-1]] + legs[-1:])
