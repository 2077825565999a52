"""The main job: risk-aware against shortest paths, driven closed loop on MCL.

For each start/goal pair of a world, plan a shortest and a risk-aware path on the
alignability cost map (OMPL, :func:`planners.plan`), drive each with the robot's lidar
cropped so that feature-poor stretches provoke errors, repeat with several seeds, and
compare the localisation error each planner's paths suffer. :func:`run_comparison` is the
pipeline (world, cost map, plans, drives, statistics); :func:`save_comparison` writes the
results folder with ``summary.csv``, ``stats.json``, the figures and every run's folder.

With a map of dynamics (``planner.dynamics_map``) a third path is planned per pair,
``risk_dynamics``: the risk-aware objective plus ``planner.dynamics_weight`` times the map's
``planner.dynamics_cost``; the ``risk_aware`` path then stays on alignability alone, so the
two differ by the map only (:func:`planner_kinds`). With actors in the world every drive
also gets its social row (``social.csv``: intrusions, contacts, distance to people).
"""

from __future__ import annotations

import csv
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pydantic import field_validator

from planners import PlanResult
from testbed.experiments import cache
from testbed.experiments.places import PairsField, StartGoal, check_pairs_text, resolve_pairs
from testbed.experiments.records import RunResult
from testbed.experiments.results import save_results, write_spec
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import (
    ExperimentConfig,
    PlannerSpec,
    experiment_part,
    study_lidar,
)
from testbed.studies.compare_stats import (
    DYNAMICS_KIND,
    PLANNER_KINDS,
    SOCIAL_COLUMNS,
    SUMMARY_COLUMNS,
    ComparisonStats,
    SocialRow,
    SummaryRow,
    comparison_stats,
)
from worlds import LidarSpec, OccupancyGrid, World
from worlds.config import Count, stage
from worlds.errors import InputError
from worlds.records import write_json

# Progress callback: ``progress(stage, done, total)``.
Progress = Callable[[str, int, int], None]


@stage("")
class CompareConfig(ExperimentConfig):
    """The comparison: the experiment spec plus the pairs and seeds to drive.

    Defaults reproduce the source study's setup: a lidar cropped to 6 m, the cost map
    from ``costmap.layer``, paths planned with ``planner`` keeping ``robot``'s planning
    clearance. Each path is planned once (``planner.seed``) and driven with seeds
    ``0 .. seeds - 1``; ``seed``, ``route`` and ``path_xy`` must stay empty (the planned
    paths are driven, with every seed).

    Args:
        pairs: The start/goal pairs: ``None`` (all the world's), indices into them,
            ``random:N`` or explicit poses (:mod:`testbed.experiments.places`).
        seeds: Runs per (pair, planner).
    """

    # A comparison plans its own paths between the world's pairs (no route, no path) and
    # drives each with seeds 0 .. seeds - 1 (no single seed).
    route: None = None
    path_xy: None = None
    seed: None = None
    lidar: LidarSpec = dataclasses.field(default_factory=study_lidar)
    pairs: PairsField = None
    seeds: Count = 3

    @field_validator("pairs")
    @classmethod
    def _random_pairs(cls, value: PairsField) -> PairsField:
        return check_pairs_text(value) if isinstance(value, str) else value


def planner_kinds(config: ExperimentConfig) -> tuple[str, ...]:
    """The kinds of path compared: ``shortest``, ``risk_aware``, and ``risk_dynamics`` when
    the spec names a map of dynamics."""
    extra = (DYNAMICS_KIND,) if config.planner.dynamics_map is not None else ()
    return (*PLANNER_KINDS, *extra)


@dataclass(frozen=True)
class PairPlans:
    """The paths planned for one start/goal pair, by kind."""

    name: str
    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    plans: dict[str, PlanResult]


@dataclass(frozen=True)
class Drive:
    """One closed-loop run of one planned path."""

    pair: str
    planner: str
    seed: int
    config: ExperimentConfig
    result: RunResult

    def row(self, plans: PairPlans) -> SummaryRow:
        """Its ``summary.csv`` row."""
        p = plans.plans[self.planner]
        s = self.result.summary()
        return SummaryRow(
            pair=self.pair,
            planner=self.planner,
            seed=self.seed,
            success=s.reached,
            path_length_m=p.length_m,
            planning_time_s=p.planning_time_s,
            cost_integral=p.cost_integral,
            ape_rmse_m=s.ape_rmse_m,
            ape_mean_m=s.ape_mean_m,
            ape_max_m=s.ape_max_m,
            time_to_goal_s=s.duration_s if s.reached else math.nan,
            collisions=s.collisions,
            outcome=s.outcome,
        )

    def social_row(self) -> SocialRow | None:
        """Its ``social.csv`` row; ``None`` without actors."""
        s = self.result.summary()
        if s.person_collisions is None:
            return None
        gap = s.min_person_distance_m
        return SocialRow(
            pair=self.pair,
            planner=self.planner,
            seed=self.seed,
            intrusion_time_s=(s.intimate_time_s or 0.0) + (s.personal_time_s or 0.0),
            intimate_time_s=s.intimate_time_s or 0.0,
            person_collisions=s.person_collisions,
            min_person_distance_m=math.nan if gap is None else gap,
        )


@dataclass(frozen=True)
class Comparison:
    """Everything the comparison produced."""

    config: CompareConfig
    world: World
    grid: OccupancyGrid
    cost: NDArray[np.float64]
    pairs: tuple[PairPlans, ...]
    drives: tuple[Drive, ...]
    cost_map_cache_hit: bool

    def rows(self) -> list[SummaryRow]:
        by_name = {p.name: p for p in self.pairs}
        return [d.row(by_name[d.pair]) for d in self.drives]

    def social_rows(self) -> list[SocialRow] | None:
        """Every drive's social row; ``None`` without actors."""
        rows = [d.social_row() for d in self.drives]
        return None if any(r is None for r in rows) else rows

    def stats(self) -> ComparisonStats:
        """Per pair mean errors by planner, and paired tests across (pair, seed)."""
        return comparison_stats(self.rows(), self.social_rows())


def run_comparison(
    config: CompareConfig, progress: Progress | None = None, cache_dir: str | Path | None = None
) -> Comparison:
    """Build the cost map, plan both paths for every pair, and drive each with every seed.

    Args:
        config: The comparison.
        progress: Called as ``progress(stage, done, total)``.
        cache_dir: Alignability-map cache folder (``None``: the user cache).

    Raises:
        InputError: Unknown world, a world without pairs, a pair index out of range, or a
            planning failure (start or goal in collision, unreachable goal).
    """
    world = cache.world(config.world)
    grid = cache.grid(config.world, config.grid_resolution_m)
    ends = comparison_pairs(config, world, grid)  # fail before the cost map is built
    cost, cache_hit = _cost_map(config, progress, cache_dir)
    pairs = plan_pairs(config, ends, progress, cache_dir)
    drives = _drive_all(config, pairs, world, grid, progress)
    return Comparison(config, world, grid, cost, pairs, drives, cache_hit)


def _cost_map(
    config: CompareConfig, progress: Progress | None, cache_dir: str | Path | None
) -> tuple[NDArray[np.float64], bool]:
    """Step 1: the alignability map for the robot's lidar (cached) as a cost per grid cell."""
    report = None if progress is None else (lambda done, total: progress("cost map", done, total))
    return cache.cost_map(
        config.world,
        config.grid_resolution_m,
        config.lidar,
        config.costmap.layer,
        cache_dir,
        progress=report,
    )


def comparison_pairs(
    config: CompareConfig, world: World, grid: OccupancyGrid
) -> tuple[StartGoal, ...]:
    """The comparison's start/goal poses (:func:`~testbed.experiments.places.resolve_pairs`).

    Raises:
        InputError: Naming ``pairs``, ``start`` or ``goal`` (see ``resolve_pairs``).
    """
    return resolve_pairs(config.pairs, world, grid, config.robot.planning_radius_m, config.places)


def plan_pairs(
    config: CompareConfig,
    pairs: tuple[StartGoal, ...],
    progress: Progress | None = None,
    cache_dir: str | Path | None = None,
) -> tuple[PairPlans, ...]:
    """Step 2: a path per pair and kind (:func:`planner_kinds`; the shortest scored on the
    cost)."""
    out = []
    for n, pair in enumerate(pairs):
        out.append(plan_pair(config, pair, cache_dir))
        if progress is not None:
            progress("plan", n + 1, len(pairs))
    return tuple(out)


def plan_pair(
    config: CompareConfig, pair: StartGoal, cache_dir: str | Path | None = None
) -> PairPlans:
    """One pair's paths by kind, from this process's cache
    (:func:`~testbed.experiments.cache.plan_path`) on :func:`run_comparison`'s cost map.

    Raises:
        InputError: Naming ``planner.time_limit_s`` when a planner found no path.
    """
    plans = {
        kind: cache.plan_path(
            config.world,
            config.grid_resolution_m,
            config.lidar,
            config.costmap.layer,
            cache_dir,
            pair.start,
            pair.goal,
            weight=0.0 if kind == "shortest" else config.planner.weight,
            planner=kind_planner(config, kind),
            robot_radius_m=config.robot.planning_radius_m,
        )
        for kind in planner_kinds(config)
    }
    for kind, p in plans.items():
        if not p.solved:
            raise InputError(
                f"the {kind} planner found no path for {pair.name} ({p.status})",
                field="planner.time_limit_s",
                hint="raise the planning time limit",
            )
    return PairPlans(pair.name, pair.start, pair.goal, plans)


def kind_planner(config: ExperimentConfig, kind: str) -> PlannerSpec:
    """The planner section a kind plans with: the map of dynamics for ``risk_dynamics``
    only (the other kinds plan without it, so their paths are those of a comparison
    without a map, from the same cache entries)."""
    if kind == DYNAMICS_KIND:
        return config.planner
    return dataclasses.replace(config.planner, dynamics_weight=0.0, dynamics_map=None)


def _drive_all(
    config: CompareConfig,
    pairs: tuple[PairPlans, ...],
    world: World,
    grid: OccupancyGrid,
    progress: Progress | None,
) -> tuple[Drive, ...]:
    """Step 3: drive every planned path with every seed."""
    jobs = [
        (p, kind, seed)
        for p in pairs
        for kind in planner_kinds(config)
        for seed in range(config.seeds)
    ]
    drives = []
    for n, (p, kind, seed) in enumerate(jobs):
        drives.append(drive(config, p, kind, seed, world, grid))
        if progress is not None:
            progress("drive", n + 1, len(jobs))
    return tuple(drives)


def drive(
    config: CompareConfig,
    plans: PairPlans,
    kind: str,
    seed: int,
    world: World,
    grid: OccupancyGrid,
) -> Drive:
    """One run: drive the pair's ``kind`` path with ``seed`` on the world and its grid."""
    path = tuple(map(tuple, plans.plans[kind].waypoints_xy.tolist()))
    run_config = experiment_part(config, path_xy=path, seed=seed)
    result = run_experiment(run_config, world=world, grid=grid)
    return Drive(plans.name, kind, seed, run_config, result)


def save_comparison(comparison: Comparison, out_dir: str | Path) -> Path:
    """Write ``summary.csv``, ``stats.json``, ``config.yaml``, the figures, ``runs/`` and
    ``index.html`` (the results as a web page, :mod:`testbed.figures.pages`); with actors
    also ``social.csv``."""
    from testbed.figures.compare import plot_comparison_errors, plot_comparison_paths
    from testbed.figures.pages import write_compare_page

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_spec(comparison.config, out / "config.yaml")
    with (out / "summary.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=SUMMARY_COLUMNS)
        writer.writeheader()
        writer.writerows(dataclasses.asdict(row) for row in comparison.rows())
    social = comparison.social_rows()
    if social is not None:
        with (out / "social.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=SOCIAL_COLUMNS)
            writer.writeheader()
            writer.writerows(dataclasses.asdict(row) for row in social)
    write_json(out / "stats.json", comparison.stats().document())
    for d in comparison.drives:
        folder = out / "runs" / f"{d.pair.replace('->', '-to-')}-{d.planner}-seed{d.seed}"
        save_results(d.result, d.config, folder, page=False)
    config = comparison.config
    paths = [
        (p.start, p.goal, {k: r.waypoints_xy for k, r in p.plans.items()}) for p in comparison.pairs
    ]
    plot_comparison_paths(
        comparison.world,
        comparison.grid,
        comparison.cost,
        config.costmap.layer,
        paths,
        config.lidar.max_range_m,
        out / "paths.png",
    )
    errors = {
        p.name: {
            kind: np.concatenate(
                [
                    d.result.error_m
                    for d in comparison.drives
                    if d.pair == p.name and d.planner == kind
                ]
            )
            for kind in planner_kinds(config)
        }
        for p in comparison.pairs
    }
    plot_comparison_errors(errors, config.seeds, out / "errors.png")
    write_compare_page(out, comparison.grid, comparison.cost, paths)
    return out
