"""The main job: risk-aware against shortest paths, driven closed loop on MCL.

For each start/goal pair of a world, plan a shortest path and a risk-aware path on the
alignability cost map (OMPL, :func:`planners.plan`), drive each with the robot's lidar
cropped so that feature-poor stretches provoke errors, repeat with several seeds, and
compare the localisation error each planner's paths suffer. :func:`run_comparison` is the
pipeline (world, cost map, plans, drives, statistics); :func:`save_comparison` writes the
results folder with ``summary.csv``, ``stats.json``, the figures and every run's folder.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from planners import DEFAULT_PLANNER, DEFAULT_WEIGHT, PlanResult, plan
from quality.alignability_map import LAYERS, costmap_for_grid, load_or_build
from testbed.experiments.runner import ExperimentConfig, RunResult, run_experiment, save_results
from worlds import LidarSpec, OccupancyGrid, World
from worlds.catalog import resolve_world
from worlds.errors import InputError

PLANNER_KINDS = ("shortest", "risk_aware")

SUMMARY_COLUMNS = (
    "pair",
    "planner",
    "seed",
    "success",
    "path_length_m",
    "planning_time_s",
    "cost_integral",
    "ape_rmse_m",
    "ape_mean_m",
    "ape_max_m",
    "time_to_goal_s",
    "collisions",
    "outcome",
)

# Progress callback: ``progress(stage, done, total)``.
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class CompareConfig:
    """The comparison experiment; defaults reproduce the source study's setup.

    Args:
        world: World spec (:func:`worlds.catalog.resolve_world`); its ``pairs`` are used.
        pairs: Indices into the world's pairs; ``None`` is all of them.
        seeds: Runs per (pair, planner), seeds ``0 .. seeds - 1`` (simulator and filter).
        lidar_range_m: The robot's lidar range (m), for the cost map and the drives; the
            source study cropped to 6 m to provoke localisation errors.
        layer: Alignability layer the cost map comes from.
        weight: The risk-aware objective is ``length + weight * integral of cost ds``.
        planner: OMPL planner (:data:`planners.PLANNERS`), for both kinds of path.
        time_limit_s: Planning time limit per path (s).
        robot_radius_m: Clearance the planner keeps (m): the robot's 0.25 m plus a margin
            for the localisation errors the experiment provokes.
        plan_seed: OMPL's seed; each path is planned once and driven with every seed.
        experiment: Everything else about the drives (MCL, odometry, control); its world,
            route, path, seed and lidar range are set per run.
        cache_dir: Alignability-map cache folder (``None``: the user cache,
            :func:`quality.alignability_map.default_cache_dir`).
    """

    world: str = "warehouse"
    pairs: tuple[int, ...] | None = None
    seeds: int = 3
    lidar_range_m: float = 6.0
    layer: str = "alpha_nobili"
    weight: float = DEFAULT_WEIGHT
    planner: str = DEFAULT_PLANNER
    time_limit_s: float = 2.0
    robot_radius_m: float = 0.45
    plan_seed: int = 0
    experiment: ExperimentConfig = field(default_factory=ExperimentConfig)
    cache_dir: str | None = None

    def __post_init__(self) -> None:
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise InputError(f"must be a positive integer, got {self.seeds!r}", field="seeds")
        if not (math.isfinite(self.lidar_range_m) and self.lidar_range_m > 0.0):
            raise InputError(
                f"must be a positive range in metres, got {self.lidar_range_m!r}",
                field="lidar_range_m",
            )
        if self.layer not in LAYERS:
            raise InputError(
                f"unknown alignability layer {self.layer!r}",
                field="layer",
                hint=f"use one of {', '.join(LAYERS)}",
            )

    @property
    def lidar(self) -> LidarSpec:
        return dataclasses.replace(self.experiment.lidar, max_range_m=self.lidar_range_m)

    def to_dict(self) -> dict[str, Any]:
        """The resolved configuration as plain YAML types."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out["pairs"] = None if self.pairs is None else list(self.pairs)
        out["experiment"] = self.experiment.to_dict()
        return out


@dataclass(frozen=True)
class PairPlans:
    """The two paths planned for one start/goal pair."""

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

    def row(self, plans: PairPlans) -> dict[str, Any]:
        """Its ``summary.csv`` row."""
        p = plans.plans[self.planner]
        s = self.result.summary()
        return {
            "pair": self.pair,
            "planner": self.planner,
            "seed": self.seed,
            "success": bool(s["reached"]),
            "path_length_m": p.length_m,
            "planning_time_s": p.planning_time_s,
            "cost_integral": p.cost_integral,
            "ape_rmse_m": s["ape_rmse_m"],
            "ape_mean_m": s["ape_mean_m"],
            "ape_max_m": s["ape_max_m"],
            "time_to_goal_s": s["duration_s"] if s["reached"] else math.nan,
            "collisions": s["collisions"],
            "outcome": s["outcome"],
        }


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

    def rows(self) -> list[dict[str, Any]]:
        by_name = {p.name: p for p in self.pairs}
        return [d.row(by_name[d.pair]) for d in self.drives]

    def stats(self) -> dict[str, Any]:
        """Per pair mean errors by planner, and paired tests across (pair, seed)."""
        return comparison_stats(self.rows())


def run_comparison(config: CompareConfig, progress: Progress | None = None) -> Comparison:
    """Build the cost map, plan both paths for every pair, and drive each with every seed.

    Raises:
        InputError: Unknown world, a world without pairs, a pair index out of range, or
            a planning failure (start or goal in collision, unreachable goal).
    """
    world = resolve_world(config.world)
    _pair_indices(config, world)  # fail before the cost map is built
    grid = OccupancyGrid.from_world(world, config.experiment.grid_resolution_m)
    cost, cache_hit = _cost_map(config, grid, progress)
    pairs = _plan_pairs(config, world, grid, cost, progress)
    drives = _drive_all(config, pairs, progress)
    return Comparison(config, world, grid, cost, pairs, drives, cache_hit)


def _cost_map(
    config: CompareConfig, grid: OccupancyGrid, progress: Progress | None
) -> tuple[NDArray[np.float64], bool]:
    """Step 1: the alignability map for the robot's lidar (cached) as a cost per grid cell."""
    report = None if progress is None else (lambda done, total: progress("cost map", done, total))
    built = load_or_build(grid, config.lidar, cache_dir=config.cache_dir, progress=report)
    return costmap_for_grid(built.map, grid, config.layer), built.cache_hit


def _plan_pairs(
    config: CompareConfig,
    world: World,
    grid: OccupancyGrid,
    cost: NDArray[np.float64],
    progress: Progress | None,
) -> tuple[PairPlans, ...]:
    """Step 2: a shortest and a risk-aware path per pair (the shortest scored on the cost)."""
    indices = _pair_indices(config, world)
    out = []
    for n, i in enumerate(indices):
        a, b = world.pairs[i]
        start, goal = world.poses([a, b])
        plans = {
            kind: plan(
                grid,
                start,
                goal,
                cost,
                weight=0.0 if kind == "shortest" else config.weight,
                planner=config.planner,
                time_limit_s=config.time_limit_s,
                seed=config.plan_seed,
                robot_radius_m=config.robot_radius_m,
            )
            for kind in PLANNER_KINDS
        }
        for kind, p in plans.items():
            if not p.solved:
                raise InputError(
                    f"the {kind} planner found no path from {a} to {b} ({p.status})",
                    field="time_limit_s",
                    hint="raise the planning time limit",
                )
        out.append(PairPlans(f"{a}->{b}", start, goal, plans))
        if progress is not None:
            progress("plan", n + 1, len(indices))
    return tuple(out)


def _pair_indices(config: CompareConfig, world: World) -> tuple[int, ...]:
    """The pairs to compare, checked against the world's."""
    if not world.pairs:
        raise InputError(f"world {world.name!r} has no start/goal pairs", field="pairs")
    indices = tuple(range(len(world.pairs))) if config.pairs is None else config.pairs
    for i in indices:
        if not 0 <= i < len(world.pairs):
            raise InputError(
                f"pair index {i} out of range", field="pairs", hint=f"0 .. {len(world.pairs) - 1}"
            )
    return indices


def _drive_all(
    config: CompareConfig, pairs: tuple[PairPlans, ...], progress: Progress | None
) -> tuple[Drive, ...]:
    """Step 3: drive every planned path with every seed."""
    jobs = [
        (p, kind, seed) for p in pairs for kind in PLANNER_KINDS for seed in range(config.seeds)
    ]
    drives = []
    for n, (p, kind, seed) in enumerate(jobs):
        run_config = dataclasses.replace(
            config.experiment,
            world=config.world,
            route=None,
            path_xy=tuple(map(tuple, p.plans[kind].waypoints_xy.tolist())),
            seed=seed,
            lidar=config.lidar,
        )
        drives.append(Drive(p.name, kind, seed, run_config, run_experiment(run_config)))
        if progress is not None:
            progress("drive", n + 1, len(jobs))
    return tuple(drives)


def comparison_stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean APE per pair and planner, and paired one-sided tests across (pair, seed).

    The test asks whether shortest paths suffer more error than risk-aware ones on the
    same pair and seed: Wilcoxon signed-rank (no normality assumed) and a paired t-test,
    on the APE rmse and on the APE max.
    """
    from scipy import stats as st

    table: dict[tuple[str, str], dict[int, dict[str, Any]]] = {}
    for r in rows:
        table.setdefault((r["pair"], r["planner"]), {})[r["seed"]] = r
    pair_names = list(dict.fromkeys(r["pair"] for r in rows))
    per_pair = {}
    for name in pair_names:
        entry = {}
        for kind in PLANNER_KINDS:
            runs = list(table.get((name, kind), {}).values())
            entry[kind] = {
                "ape_rmse_m": float(np.mean([r["ape_rmse_m"] for r in runs])),
                "ape_max_m": float(np.mean([r["ape_max_m"] for r in runs])),
                "success_rate": float(np.mean([r["success"] for r in runs])),
                "path_length_m": float(runs[0]["path_length_m"]),
            }
        entry["risk_aware_lower_error"] = (
            entry["risk_aware"]["ape_rmse_m"] < entry["shortest"]["ape_rmse_m"]
        )
        entry["length_overhead"] = (
            entry["risk_aware"]["path_length_m"] / entry["shortest"]["path_length_m"] - 1.0
        )
        per_pair[name] = entry
    tests = {}
    for metric in ("ape_rmse_m", "ape_max_m"):
        short, risk = [], []
        for name in pair_names:
            a, b = table.get((name, "shortest"), {}), table.get((name, "risk_aware"), {})
            for seed in sorted(set(a) & set(b)):
                short.append(a[seed][metric])
                risk.append(b[seed][metric])
        diff = np.array(short) - np.array(risk)
        test: dict[str, Any] = {"n": len(diff), "mean_difference": float(np.mean(diff))}
        if len(diff) >= 2 and np.any(diff != 0.0):
            test["wilcoxon_p"] = float(st.wilcoxon(diff, alternative="greater").pvalue)
            test["t_test_p"] = float(st.ttest_1samp(diff, 0.0, alternative="greater").pvalue)
        tests[metric] = test
    wins = sum(e["risk_aware_lower_error"] for e in per_pair.values())
    return {
        "pairs": per_pair,
        "risk_aware_lower_error_pairs": int(wins),
        "n_pairs": len(per_pair),
        "paired_tests_shortest_minus_risk_aware": tests,
    }


def save_comparison(comparison: Comparison, out_dir: str | Path) -> Path:
    """Write ``summary.csv``, ``stats.json``, ``config.yaml``, the figures and ``runs/``."""
    import yaml

    from testbed.figures.compare import plot_comparison_errors, plot_comparison_paths

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(comparison.config.to_dict(), sort_keys=False))
    with (out / "summary.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=SUMMARY_COLUMNS)
        writer.writeheader()
        writer.writerows(comparison.rows())
    (out / "stats.json").write_text(json.dumps(comparison.stats(), indent=2) + "\n")
    for d in comparison.drives:
        folder = out / "runs" / f"{d.pair.replace('->', '-to-')}-{d.planner}-seed{d.seed}"
        save_results(d.result, d.config, folder)
    plot_comparison_paths(comparison, out / "paths.png")
    plot_comparison_errors(comparison, out / "errors.png")
    return out
