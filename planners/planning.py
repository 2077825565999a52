"""Shortest and risk-aware paths over an occupancy grid with OMPL.

:func:`plan` solves one start/goal query for a disc robot: states are ``(x, y)`` in the
grid frame, validity and motion validity come from the grid inflated by the robot radius
(exact per cell, see :mod:`planners.objectives`), and the objective is either OMPL's path
length (``weight = 0`` or no cost layer) or the risk-aware ``length + weight * integral of
risk ds`` (:class:`~planners.objectives.RiskObjective`). OMPL's own path simplifier ignores
a custom cost and straightens risk-aware detours away, so the solution is refined by a
cost-aware local optimiser instead (:func:`refine_path`: shortcuts and vertex moves, each
accepted only when it lowers the objective and stays collision-free).

Budget and seeding: a search stops after an iteration budget (each planner's default, see
:data:`PLANNERS`, or ``max_iterations``) or a wall-clock limit (``time_limit_s``), whichever
comes first. ``seed`` seeds OMPL's global random number generator before the planner is
made, so a search stopped by its iteration budget is reproducible: the same seed gives the
same plan on any machine. One stopped by the clock (``iterations`` below the budget) ran
as many iterations as the machine managed and is not.

The waypoints are the polyline's vertices in the world frame. Every straight segment
between them is collision-free exactly (for the inflated grid), so a path follower such as
:class:`testbed.control.pure_pursuit.PurePursuit` can follow the segments directly.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from planners.objectives import CostGrid, GridMotionValidator, RiskObjective
from planners.refine import refine_path
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.robot import RobotSpec

# The disc planners keep free of obstacles by default: the robot's radius plus its planning
# margin (worlds.robot.RobotSpec, the one source of both): room for the rasterised map (a
# box edge lies up to one cell beyond its outermost occupied cell centre), for tracking
# errors of the path follower and for localisation errors (m).
ROBOT_RADIUS_M = RobotSpec().planning_radius_m
# Weight of the risk integral: one metre of risk 1 costs as much as this many metres of
# path (for a cost layer in [0, 1]).
DEFAULT_WEIGHT = 4.0
# A safety cap: the planners' iteration budgets normally end the search well before it
# (about a second on one loaded core), which keeps the default plans reproducible (s).
DEFAULT_TIME_LIMIT_S = 5.0
# OMPL's seeds are 32-bit and must not be 0: seed k is passed on as k + 1.
MAX_SEED = 2**31 - 1

Status = Literal["exact", "approximate", "failed"]


@dataclass(frozen=True)
class PlannerSpec:
    """A planner of the registry.

    Args:
        name: Registry key (what a user types).
        label: Display name.
        make: Builds the configured OMPL planner for a space information.
        anytime: Whether it keeps improving its solution until the budget runs out (FMT*
            is not: it stops after one pass over its fixed sample set).
        iterations: Default iteration budget of :func:`plan`: on the shipped worlds the
            plan is then within a few percent of the grid optimum, in about a second.
        reverses_costs: Whether it takes a motion's cost for its reverse's when it rewires
            (OMPL's RRT* family, unless the objective's ``isSymmetric`` says otherwise, an
            override ompl 2.0.1 does not dispatch to Python): fine for costs that ignore
            the heading, wrong for the ``upstream`` dynamics cost, which it refuses.
    """

    name: str
    label: str
    make: Callable[[ob.SpaceInformation], ob.Planner]
    anytime: bool
    iterations: int
    reverses_costs: bool = False


# FMT* samples once; enough for the narrowest passages of the shipped worlds (it stops by
# itself after one pass, so its iteration budget is no limit).
FMT_SAMPLES = 1500
UNLIMITED_ITERATIONS = 10**9


def _fmt_star(si: ob.SpaceInformation) -> ob.Planner:
    planner = og.FMT(si)
    planner.setNumSamples(FMT_SAMPLES)
    planner.setHeuristics(True)  # A*-like ordering on the (admissible) cost-to-go
    return planner


PLANNERS: dict[str, PlannerSpec] = {
    spec.name: spec
    for spec in (
        PlannerSpec("rrt_star", "RRT*", og.RRTstar, True, 1500, reverses_costs=True),
        PlannerSpec(
            "informed_rrt_star",
            "Informed RRT*",
            og.InformedRRTstar,
            True,
            1500,
            reverses_costs=True,
        ),
        PlannerSpec("bit_star", "BIT*", og.BITstar, anytime=True, iterations=15000),
        PlannerSpec("fmt_star", "FMT*", _fmt_star, anytime=False, iterations=UNLIMITED_ITERATIONS),
    )
}
DEFAULT_PLANNER = "rrt_star"


@dataclass(frozen=True, eq=False)
class PlanResult:
    """One planned path and how it was found.

    Args:
        waypoints_xy: ``(K, 2)`` world-frame polyline vertices (m), start first, goal last;
            ``(0, 2)`` when planning failed.
        length_m: Path length (m).
        cost_integral: Exact integral of the risk layer along the path (risk x m); 0 without
            a cost layer.
        objective: The value minimised: ``length_m + weight * cost_integral`` (the length
            for a shortest path, ``weight = 0``).
        weight: Weight of the risk integral in the objective.
        status: ``exact`` (reaches the goal), ``approximate`` (ends short of it) or
            ``failed`` (no path).
        planning_time_s: Wall time of the search and the refinement (s).
        planner: Registry name of the planner (``grid_astar_16`` for the grid reference).
        iterations: Planner iterations used (termination checks; expansions for the grid).
        motion_cost_calls: Python ``motionCost`` calls (0 for the C++ length objective).
        dynamics_integral: Exact integral of the unweighted dynamics cost (0 without one).
    """

    waypoints_xy: NDArray[np.float64]
    length_m: float
    cost_integral: float
    objective: float
    weight: float
    status: Status
    planning_time_s: float
    planner: str
    iterations: int
    motion_cost_calls: int
    dynamics_integral: float = 0.0

    def __post_init__(self) -> None:
        waypoints = np.array(self.waypoints_xy, dtype=float).reshape(-1, 2)
        waypoints.setflags(write=False)
        object.__setattr__(self, "waypoints_xy", waypoints)

    @property
    def solved(self) -> bool:
        """Whether the path reaches the goal."""
        return self.status == "exact"


def resolve_planner(name: str) -> PlannerSpec:
    """The registry entry for ``name``; :class:`InputError` listing the known ones if absent."""
    if name not in PLANNERS:
        raise InputError(
            f"unknown planner {name!r}",
            field="planner",
            hint=f"use one of {', '.join(PLANNERS)}",
        )
    return PLANNERS[name]


def plan(
    grid: OccupancyGrid,
    start: ArrayLike,
    goal: ArrayLike,
    cost: ArrayLike | None = None,
    *,
    weight: float = DEFAULT_WEIGHT,
    planner: str = DEFAULT_PLANNER,
    time_limit_s: float = DEFAULT_TIME_LIMIT_S,
    max_iterations: int | None = None,
    seed: int = 0,
    robot_radius_m: float = ROBOT_RADIUS_M,
    refine: bool = True,
    allow_unknown: bool = False,
    dynamics: ArrayLike | None = None,
    dynamics_weight: float = 0.0,
    dynamics_cost: str = "intensity",
) -> PlanResult:
    """Plan a path from ``start`` to ``goal`` with an OMPL planner.

    Args:
        grid: The map; unknown cells are blocked unless ``allow_unknown``.
        start, goal: World ``(x, y)`` or ``(x, y, yaw)`` (m); yaws are ignored.
        cost: ``(H, W)`` risk layer on the grid's cells (finite, ``>= 0``; e.g. an
            alignability cost in ``[0, 1]``), or ``None``.
        weight: Weight of the risk integral; with ``0`` (or no cost layer) the objective
            is OMPL's path length and the plan is a shortest path.
        planner: A :data:`PLANNERS` key.
        time_limit_s: Wall-clock limit of the search (s).
        max_iterations: Iteration budget (``None``: the planner's default); the search
            stops at the budget or the time limit, whichever comes first.
        seed: Seeds OMPL's random number generator.
        robot_radius_m: Disc footprint radius the grid is inflated by (m).
        refine: Post-process with the cost-aware :func:`refine_path`.
        allow_unknown: Let paths cross unknown cells, as nav2's ``allow_unknown``; by
            default they are invalid and kept at ``robot_radius_m`` like obstacles.
        dynamics, dynamics_weight, dynamics_cost: A map of dynamics' cost on the grid's
            cells, its weight and kind (:meth:`CostGrid.build`); weight 0 ignores it.

    Raises:
        InputError: Bad cost layer, weight, radius, planner, budget or dynamics layer;
            start or goal outside the map or in collision; goal unreachable.
    """
    spec = resolve_planner(planner)
    if not (np.isfinite(time_limit_s) and time_limit_s > 0.0):
        raise InputError(
            f"must be a positive number of seconds, got {time_limit_s!r}", field="time_limit_s"
        )
    if not 0 <= seed < MAX_SEED:
        raise InputError(f"must be an integer in [0, {MAX_SEED}), got {seed!r}", field="seed")
    if max_iterations is not None and max_iterations < 1:
        raise InputError(
            f"must be a positive integer, got {max_iterations!r}", field="max_iterations"
        )
    cost_grid = CostGrid.build(
        grid, cost, weight, robot_radius_m, allow_unknown, dynamics, dynamics_weight, dynamics_cost
    )
    if cost_grid.directional and spec.reverses_costs:
        raise InputError(
            f"{spec.label} reuses a motion's cost for its reverse, and the upstream cost "
            "depends on the direction",
            field="planner",
            hint="plan the upstream cost with bit_star or fmt_star",
        )
    endpoints = cost_grid.check_endpoints(start, goal)
    t0 = time.perf_counter()
    budget = spec.iterations if max_iterations is None else max_iterations
    if np.array_equal(endpoints[0], endpoints[1]):
        # Nothing to plan (and Informed RRT*'s sampling ellipse would be degenerate).
        return result_from_path(cost_grid, endpoints, "exact", 0.0, spec.name, 0, 0)
    path, status, iterations, calls = _solve(cost_grid, endpoints, spec, time_limit_s, budget, seed)
    if refine and len(path) > 2:
        path = refine_path(cost_grid, path)
    elapsed = time.perf_counter() - t0
    return result_from_path(cost_grid, path, status, elapsed, spec.name, iterations, calls)


def _solve(
    cost_grid: CostGrid,
    endpoints: NDArray[np.float64],
    spec: PlannerSpec,
    time_limit_s: float,
    budget: int,
    seed: int,
) -> tuple[NDArray[np.float64], Status, int, int]:
    """Run OMPL; the grid-frame path ``(K, 2)``, its status, iterations and motionCost calls."""
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)  # re-seeding after the first plan logs a spurious error
    ou.RNG.setSeed(seed + 1)  # OMPL rejects a seed of 0
    ou.setLogLevel(ou.LOG_WARN)
    try:
        ss, objective = simple_setup(cost_grid, endpoints, spec)
        iterations = 0
        deadline = time.perf_counter() + time_limit_s

        def done() -> bool:
            nonlocal iterations
            if iterations >= budget or time.perf_counter() > deadline:
                return True
            iterations += 1
            return False

        solved = ss.solve(ob.PlannerTerminationCondition(done))
        status = _status(str(solved))
        path = _states(ss.getSolutionPath()) if status != "failed" else np.zeros((0, 2))
        calls = objective.motion_cost_calls if isinstance(objective, RiskObjective) else 0
    finally:
        ou.setLogLevel(level)
    return path, status, iterations, calls


def simple_setup(
    cost_grid: CostGrid, endpoints: NDArray[np.float64], spec: PlannerSpec
) -> tuple[og.SimpleSetup, ob.OptimizationObjective]:
    """An OMPL problem over the grid frame's box: the SimpleSetup and its objective.

    Args:
        cost_grid: Validity and cost.
        endpoints: ``(2, 2)`` grid-frame start and goal (m), already checked.
        spec: The planner to set.

    Returns:
        The set-up ``SimpleSetup`` and its objective (keep both alive while planning).
    """
    width, height = cost_grid.extent_m
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, 0.0)
    bounds.setHigh(0, width)
    bounds.setLow(1, 0.0)
    bounds.setHigh(1, height)
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    blocked = cost_grid.blocked
    h, w = cost_grid.shape
    cell_per_m = 1.0 / cost_grid.resolution_m

    def valid(state: ob.State) -> bool:
        # States lie inside the bounds (>= 0), so truncation is the floor.
        ix, iy = int(state[0] * cell_per_m), int(state[1] * cell_per_m)
        return 0 <= ix < w and 0 <= iy < h and not blocked[iy, ix]

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    si.setMotionValidator(GridMotionValidator(si, cost_grid))
    if cost_grid.has_cost:
        objective: ob.OptimizationObjective = RiskObjective(si, cost_grid)
    else:
        objective = ob.PathLengthOptimizationObjective(si)
    ss.setOptimizationObjective(objective)
    start, goal = si.allocState(), si.allocState()
    for state, xy in ((start, endpoints[0]), (goal, endpoints[1])):
        state[0], state[1] = float(xy[0]), float(xy[1])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(spec.make(si))
    ss.setup()
    return ss, objective


def _states(path: og.PathGeometric) -> NDArray[np.float64]:
    return np.array(
        [(path.getState(i)[0], path.getState(i)[1]) for i in range(path.getStateCount())]
    ).reshape(-1, 2)


def _status(ompl_status: str) -> Status:
    if ompl_status == "Exact solution":
        return "exact"
    if ompl_status == "Approximate solution":
        return "approximate"
    return "failed"


def result_from_path(
    cost_grid: CostGrid,
    path_grid: NDArray[np.float64],
    status: Status,
    elapsed_s: float,
    planner: str,
    iterations: int,
    motion_cost_calls: int,
) -> PlanResult:
    """Evaluate a grid-frame path ``(K, 2)`` exactly and wrap it as a :class:`PlanResult`."""
    length, risk, objective = cost_grid.path_stats(path_grid) if len(path_grid) else (0.0,) * 3
    return PlanResult(
        waypoints_xy=cost_grid.to_world(path_grid) if len(path_grid) else np.zeros((0, 2)),
        length_m=length,
        cost_integral=risk,
        objective=objective,
        weight=cost_grid.weight,
        status=status,
        planning_time_s=elapsed_s,
        planner=planner,
        iterations=iterations,
        motion_cost_calls=motion_cost_calls,
        dynamics_integral=cost_grid.dynamics_integral(path_grid) if len(path_grid) else 0.0,
    )
