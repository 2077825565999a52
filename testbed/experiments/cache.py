"""What runs share, built once per process: worlds, grids, cost maps and planned paths.

A comparison or a sweep is many runs over few worlds, lidars and pairs. Each process (the
coordinator running serially, a pool worker, a Ray worker) keeps what its runs have in
common here, keyed by exactly the inputs it is built from, so a later run with the same
inputs gets the same object back instead of rebuilding it:

- the world (:func:`world`) and its occupancy grid (:func:`grid`), whose Euclidean
  distance field (m), the input of the localiser's likelihood field, is computed once
  with it;
- the alignability cost map per (world, grid resolution, lidar, layer) (:func:`cost_map`,
  also cached on disk by :func:`~testbed.experiments.alignability_layers.load_or_build`);
- the occlusion layer of a map of dynamics and its combination with the alignability cost
  (:func:`occlusion`, also cached on disk by
  :func:`~testbed.experiments.dynamics_layers.load_or_build_occlusion`);
- every planned path, keyed by all its planning inputs (:func:`plan_path`). The planner
  has its own seed and its iteration budget ends the search (``planner.time_limit_s`` is
  only a cap; an anytime planner that misses the goal retries with the budget doubled,
  then the exact grid A* plans it), so a path is a pure function of these inputs and
  caching it changes no number: a run's results depend on its config and seed alone,
  whichever process ran it and whatever it ran before.

Cached arrays are read-only; the objects are shared by every run of the process.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from planners import PLANNERS, PlanResult, grid_plan, plan
from quality.alignability.layers import AlignabilityMap, costmap_for_grid
from testbed.experiments.alignability_layers import load_or_build
from testbed.experiments.spec import PlannerSpec
from worlds import LidarSpec, OccupancyGrid, World
from worlds.catalog import resolve_world

# An anytime plan that misses the goal retries with its iteration budget doubled up to
# this many times (a large building's corridors outgrow the budgets of the shipped worlds).
BUDGET_DOUBLINGS = 4
# Progress of a cost map build: ``progress(done, total)``.
BuildProgress = Callable[[int, int], None]


@dataclass
class _Caches:
    worlds: dict[str, World] = field(default_factory=dict)
    grids: dict[tuple[str, float], OccupancyGrid] = field(default_factory=dict)
    costs: dict[tuple[object, ...], NDArray[np.float64]] = field(default_factory=dict)
    plans: dict[tuple[object, ...], PlanResult] = field(default_factory=dict)
    dynamics: dict[tuple[object, ...], NDArray[np.float64]] = field(default_factory=dict)
    occlusion: dict[tuple[object, ...], AlignabilityMap] = field(default_factory=dict)


_CACHE = _Caches()


def clear() -> None:
    """Forget everything cached in this process (benchmarks measure the cold cost)."""
    global _CACHE
    _CACHE = _Caches()


def world(spec: str) -> World:
    """The world of a spec (:func:`worlds.catalog.resolve_world`), resolved once."""
    if spec not in _CACHE.worlds:
        _CACHE.worlds[spec] = resolve_world(spec)
    return _CACHE.worlds[spec]


def grid(spec: str, resolution_m: float) -> OccupancyGrid:
    """The world's occupancy grid at ``resolution_m``, its distance field computed."""
    key = (spec, resolution_m)
    if key not in _CACHE.grids:
        built = OccupancyGrid.from_world(world(spec), resolution_m)
        _ = built.distance_field  # cached on the grid: the likelihood field's input
        _CACHE.grids[key] = built
    return _CACHE.grids[key]


def cost_map(
    spec: str,
    resolution_m: float,
    lidar: LidarSpec,
    layer: str,
    cache_dir: str | Path | None = None,
    progress: BuildProgress | None = None,
) -> tuple[NDArray[np.float64], bool]:
    """The alignability cost per grid cell for the robot's lidar.

    Returns:
        ``(cost, cached)``: ``(H, W)`` cost in ``[0, 1]`` (read-only), and whether it came
        from a cache (this process's or the disk's) rather than a fresh build.
    """
    key = (spec, resolution_m, lidar, layer, None if cache_dir is None else str(cache_dir))
    if key in _CACHE.costs:
        return _CACHE.costs[key], True
    g = grid(spec, resolution_m)
    built = load_or_build(g, lidar, cache_dir=cache_dir, progress=progress)
    cost = costmap_for_grid(built.map, g, layer)
    cost.setflags(write=False)
    _CACHE.costs[key] = cost
    return cost, built.cache_hit


def occlusion(
    spec: str,
    resolution_m: float,
    lidar: LidarSpec,
    layer: str,
    dynamics_map: str,
    cache_dir: str | Path | None = None,
) -> AlignabilityMap:
    """The occlusion layer of ``dynamics_map`` and its combination with the alignability
    ``layer``'s cost, on the alignability layers' cells (layers ``occlusion`` and
    ``combined``, :func:`~testbed.experiments.dynamics_layers.occlusion_map`).

    Args:
        spec, resolution_m, lidar, layer: Which world, grid, lidar and alignability layer
            (as :func:`cost_map`).
        dynamics_map: A map of dynamics file (:func:`quality.dynamics.files.read_map`).
        cache_dir: The alignability cache folder (``None``: the user caches); the
            occlusion layers go into its ``occlusion`` subfolder.
    """
    key = (
        spec,
        resolution_m,
        lidar,
        layer,
        dynamics_map,
        None if cache_dir is None else str(cache_dir),
    )
    if key not in _CACHE.occlusion:
        from quality.dynamics.files import read_map
        from testbed.experiments.dynamics_layers import load_or_build_occlusion

        g = grid(spec, resolution_m)
        amap = load_or_build(g, lidar, cache_dir=cache_dir).map
        folder = None if cache_dir is None else Path(cache_dir) / "occlusion"
        _CACHE.occlusion[key] = load_or_build_occlusion(
            g,
            lidar,
            read_map(dynamics_map),
            amap.resolution_m,
            amap.to_costmap(layer),
            cache_dir=folder,
        ).map
    return _CACHE.occlusion[key]


def plan_path(
    spec: str,
    resolution_m: float,
    lidar: LidarSpec,
    layer: str,
    cache_dir: str | Path | None,
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    weight: float,
    planner: PlannerSpec,
    robot_radius_m: float,
) -> PlanResult:
    """A path planned on :func:`cost_map`'s cost (:func:`planners.plan`), once per inputs.

    An anytime planner that stops short of the goal within its iteration budget (long
    corridors of a large building) retries with the budget doubled, up to
    :data:`BUDGET_DOUBLINGS` times; budgets, not the clock, end each try. Should it still
    miss, the exact grid A* on the same objective plans the path
    (:func:`planners.grid_plan`, its ``planner`` field says so). A plan found on the first
    try is the planner's default.

    Args:
        spec, resolution_m, lidar, layer, cache_dir: Which cost map (see :func:`cost_map`).
        start, goal: World poses ``(x, y[, yaw])`` (m, rad).
        weight: The risk weight (0: a shortest path).
        planner: Planner name, time cap, seed, ``allow_unknown`` and the map of dynamics
            (``dynamics_map``, ``dynamics_weight``, ``dynamics_cost``), which adds to the
            risk-aware objective only: a shortest path (``weight`` 0) stays one.
            ``planner.weight`` is not used.
        robot_radius_m: Planning clearance (m).
    """
    key = (
        spec,
        resolution_m,
        lidar,
        layer,
        None if cache_dir is None else str(cache_dir),
        tuple(np.asarray(start, dtype=float).tolist()),
        tuple(np.asarray(goal, dtype=float).tolist()),
        float(weight),
        planner.name,
        planner.time_limit_s,
        planner.seed,
        planner.allow_unknown,
        robot_radius_m,
        planner.dynamics_map,
        planner.dynamics_weight,
        planner.dynamics_cost,
    )
    if key not in _CACHE.plans:
        cost, _ = cost_map(spec, resolution_m, lidar, layer, cache_dir)
        g = grid(spec, resolution_m)
        dynamics = _dynamics(g, spec, planner) if weight > 0.0 else None  # shortest stays so
        _CACHE.plans[key] = _plan(g, start, goal, cost, weight, planner, robot_radius_m, dynamics)
    return _CACHE.plans[key]


def _dynamics(g: OccupancyGrid, spec: str, planner: PlannerSpec) -> NDArray[np.float64] | None:
    """``planner.dynamics_map``'s cost layer on the grid (:func:`quality.dynamics.layers.
    planner_layer`), once per map, grid and cost kind; ``None`` without a map or weight."""
    if planner.dynamics_map is None or planner.dynamics_weight == 0.0:
        return None
    key = (planner.dynamics_map, spec, g.resolution_m, planner.dynamics_cost)
    if key not in _CACHE.dynamics:
        from quality.dynamics.files import read_map
        from quality.dynamics.layers import planner_layer

        layer = planner_layer(read_map(planner.dynamics_map), g, planner.dynamics_cost)
        layer.flags.writeable = False
        _CACHE.dynamics[key] = layer
    return _CACHE.dynamics[key]


def _plan(
    g: OccupancyGrid,
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    cost: NDArray[np.float64],
    weight: float,
    planner: PlannerSpec,
    robot_radius_m: float,
    dynamics: NDArray[np.float64] | None,
) -> PlanResult:
    registered = PLANNERS[planner.name]
    common = {
        "weight": weight,
        "robot_radius_m": robot_radius_m,
        "allow_unknown": planner.allow_unknown,
        "dynamics": dynamics,
        "dynamics_weight": planner.dynamics_weight if dynamics is not None else 0.0,
        "dynamics_cost": planner.dynamics_cost,
    }
    for doubling in range(BUDGET_DOUBLINGS + 1):
        result = plan(
            g,
            start,
            goal,
            cost,
            planner=planner.name,
            time_limit_s=planner.time_limit_s,
            max_iterations=registered.iterations * 2**doubling if doubling else None,
            seed=planner.seed,
            **common,
        )
        if result.status == "exact" or not registered.anytime:
            break
    if result.status != "exact":
        result = grid_plan(g, start, goal, cost, **common)
    return result
