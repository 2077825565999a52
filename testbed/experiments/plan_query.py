"""One planning query: shortest and risk-aware OMPL paths against the exact grid optimum.

:func:`plan_query` plans a start/goal query on a world's rasterised map three ways (OMPL
with the risk weight at 0, OMPL risk-aware, and the A* optimum on the same cost and
validity) and, given a path, draws them (:func:`testbed.figures.plans.plot_plans`). The
risk layer is named as on the command line (:func:`cost_layer`), the query by a world's
pair or by explicit points (:func:`query_poses`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from planners import DEFAULT_PLANNER, DEFAULT_WEIGHT, ROBOT_RADIUS_M, PlanResult, grid_plan, plan
from planners.planning import DEFAULT_TIME_LIMIT_S
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.world import World

# The three plans of a query, in planning order; the last is the reference.
SHORTEST, RISK_AWARE, GRID_OPTIMUM = "shortest", "risk-aware", "grid optimum"

# ``progress(step, done, total)`` before each plan (``done`` plans finished).
Progress = Callable[[str, int, int], None]


def cost_layer(spec: str, grid: OccupancyGrid) -> NDArray[np.float64] | None:
    """The risk layer a ``--cost`` option names: ``none``, ``open-space`` or an ``.npy`` file."""
    from planners import open_space_risk

    if spec == "none":
        return None
    if spec == "open-space":
        return open_space_risk(grid)
    path = Path(spec)
    if path.suffix != ".npy" or not path.is_file():
        raise InputError(
            f"no cost layer {spec!r}",
            field="cost",
            hint="use 'open-space', 'none' or an existing .npy file",
        )
    return np.load(path)


def query_poses(
    world: World,
    pair: int = 0,
    start_xy: NDArray[np.float64] | None = None,
    goal_xy: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], str]:
    """Start, goal and a label: the given points if any, else the world's pair ``pair``.

    Raises:
        InputError: Only one of start and goal, a world without pairs, or no such pair.
    """
    if (start_xy is None) != (goal_xy is None):
        raise InputError("give both --start and --goal, or neither", field="start")
    if start_xy is not None and goal_xy is not None:
        return start_xy, goal_xy, "query"
    if not world.pairs:
        raise InputError(
            f"world {world.name!r} has no start/goal pairs",
            field="pair",
            hint="give --start x,y and --goal x,y",
        )
    if not 0 <= pair < len(world.pairs):
        raise InputError(
            f"pair {pair} does not exist",
            field="pair",
            hint=f"use 0..{len(world.pairs) - 1}",
        )
    a, b = world.pairs[pair]
    s, g = world.poses([a, b])
    return s, g, f"{a}-{b}"


@dataclass(frozen=True, eq=False)
class QueryPlans:
    """The plans of one query.

    Args:
        grid: The robot's map the plans were made on.
        risk: ``(H, W)`` risk layer, or ``None`` (shortest paths only).
        label: The query's name (``<a>-<b>`` for a world's pair, ``query`` for points).
        plans: :data:`SHORTEST`, :data:`RISK_AWARE` (when there is a risk layer) and
            :data:`GRID_OPTIMUM`, in that order.
        figure: The figure written, if any.
    """

    grid: OccupancyGrid
    risk: NDArray[np.float64] | None
    label: str
    plans: Mapping[str, PlanResult]
    figure: Path | None = None

    @property
    def reference(self) -> PlanResult:
        """The grid optimum the OMPL plans are compared with."""
        return self.plans[GRID_OPTIMUM]


def plan_query(
    world: World,
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    label: str,
    cost: str = "open-space",
    resolution_m: float = 0.05,
    planner: str = DEFAULT_PLANNER,
    weight: float = DEFAULT_WEIGHT,
    time_limit_s: float = DEFAULT_TIME_LIMIT_S,
    max_iterations: int | None = None,
    seed: int = 0,
    robot_radius_m: float = ROBOT_RADIUS_M,
    out: str | Path | None = None,
    progress: Progress | None = None,
) -> QueryPlans:
    """Plan a query shortest and risk-aware with OMPL and exactly on the grid.

    Args:
        world: The world; rasterised at ``resolution_m`` (m).
        start, goal: ``(2,)`` or ``(3,)`` world points (m), e.g. from :func:`query_poses`.
        label: The query's name.
        cost: The risk layer (:func:`cost_layer`); ``none`` skips the risk-aware plan.
        planner, weight, time_limit_s, max_iterations, seed, robot_radius_m: As
            :func:`planners.plan` (the grid optimum takes the weight and the radius).
        out: PNG to draw the plans to; ``None`` draws nothing.
        progress: Called as ``progress(step, done, total)`` before each plan.
    """
    grid = OccupancyGrid.from_world(world, resolution_m)
    risk = cost_layer(cost, grid)
    ompl = {
        "planner": planner,
        "time_limit_s": time_limit_s,
        "max_iterations": max_iterations,
        "seed": seed,
        "robot_radius_m": robot_radius_m,
    }
    steps = {
        SHORTEST: lambda: plan(grid, start, goal, risk, weight=0.0, **ompl),
        RISK_AWARE: lambda: plan(grid, start, goal, risk, weight=weight, **ompl),
        GRID_OPTIMUM: lambda: grid_plan(
            grid, start, goal, risk, weight=weight, robot_radius_m=robot_radius_m
        ),
    }
    if risk is None:
        del steps[RISK_AWARE]
    plans: dict[str, PlanResult] = {}
    for done, (name, step) in enumerate(steps.items()):
        if progress is not None:
            progress(name, done, len(steps))
        plans[name] = step()
    figure = None
    if out is not None:
        from testbed.figures.plans import plot_plans  # matplotlib: only when drawing

        figure = plot_plans(world, grid, risk, plans, out)
    return QueryPlans(grid, risk, label, MappingProxyType(plans), figure)
