"""Shortest and risk-aware paths over an occupancy grid with OMPL, and their exact grid reference.

``plan(grid, start, goal, cost, weight=...)`` plans with a registered OMPL planner; the
risk-aware objective is ``length + weight * integral of cost ds`` (plus a map of dynamics'
intensity or upstream cost), exact over grid cells.
``grid_plan`` is the A* optimum on the same cost and validity; ``planners.benchmark``
writes OMPL benchmark logs and a Planner Arena database. Imports ``worlds`` only.
"""

from planners.grid_reference import cost_ratio, grid_plan
from planners.integrals import DYNAMICS_COSTS
from planners.objectives import CostGrid, open_space_risk
from planners.planning import (
    DEFAULT_PLANNER,
    DEFAULT_WEIGHT,
    PLANNERS,
    ROBOT_RADIUS_M,
    PlannerSpec,
    PlanResult,
    plan,
)

__all__ = [
    "DEFAULT_PLANNER",
    "DEFAULT_WEIGHT",
    "DYNAMICS_COSTS",
    "PLANNERS",
    "ROBOT_RADIUS_M",
    "CostGrid",
    "PlanResult",
    "PlannerSpec",
    "cost_ratio",
    "grid_plan",
    "open_space_risk",
    "plan",
]
