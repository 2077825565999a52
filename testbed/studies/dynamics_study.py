"""Planning around the crowd: does a map of dynamics keep the robot out of people's way?

People walk the warehouse (the social-force crowd of :mod:`testbed.sim.actors`) on
:data:`STUDY_WAYS`: the south and north passages and the odd aisles (1, 3, 5), both
directions, while the even aisles stay empty. ``run()`` is five steps:

1. **Train**: drive every pair's shortest path with each of ``train_seeds`` (seeds never
   used for testing) and log the people;
2. **Map**: build a map of dynamics from those tracks
   (:func:`~testbed.studies.dynamics_map.map_from_runs`, every cell watched for the runs'
   summed time) and write it as ``dynamics.npz``;
3. **Compare**: ``shortest``, ``risk_aware`` and ``risk_dynamics`` (risk-aware plus
   ``planner.dynamics_weight`` times the map's ``planner.dynamics_cost``) on every pair,
   driven closed loop with seeds ``0 .. seeds - 1`` among people
   (:func:`~testbed.studies.compare.run_comparison`; its statistics hold the paired one-sided
   Wilcoxon tests on APE and on the personal-space intrusions, :mod:`compare_stats`);
4. **Pareto**: the ``risk_dynamics`` paths again for each of ``dynamics_weights``: mean
   intrusion time against mean length overhead;
5. **Predict**: does the occlusion layer of the map (the expected share of the scan that
   people hide, :mod:`testbed.experiments.dynamics_layers`) rank the steps of the drives
   by their error, beside the alignability cost alone and the two combined? Spearman and
   ROC-AUC for error above ``error_threshold_m`` over every step, and a Granger test of
   occlusion -> error per drive (:mod:`quality.granger`).

Per drive (``drives.csv``): length, APE, the intrusion time (nearest person within 1.2 m
disc to disc, HuNavSim's personal and intimate zones), the contacts (steps blocked by a
person), the smallest distance to a person and the time in busy cells (cells whose
intensity is at least :data:`BUSY_SHARE` of the map's busiest).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from quality.alignability.cost_ramps import CostmapConfig
from quality.alignability.layers import AlignabilityMap
from quality.dynamics.files import save_npz
from quality.dynamics.mod import MapOfDynamics
from quality.granger import granger_test, predictive_scores
from testbed.control.recoveries import RecoveryConfig
from testbed.experiments import cache
from testbed.experiments.alignability_layers import load_or_build
from testbed.experiments.dynamics_layers import COMBINED, OCCLUSION
from testbed.experiments.results import write_spec
from testbed.experiments.spec import PlannerSpec
from testbed.sim.actor_config import ActorsSpec
from testbed.studies.compare import (
    CompareConfig,
    Comparison,
    Drive,
    Progress,
    comparison_pairs,
    drive,
    plan_pairs,
    run_comparison,
    save_comparison,
)
from testbed.studies.compare_stats import DYNAMICS_KIND, PairedTest
from testbed.studies.dynamics_map import map_from_runs
from testbed.studies.map_quality import write_csv
from worlds.config import NonNegativeFloat, NonNegativeInt, PositiveFloat, stage
from worlds.errors import InputError
from worlds.records import write_json
from worlds.se2 import segment_lengths

# The warehouse's south and north passages (on its perimeter route) and its odd aisles,
# each clear of the shelves and pallets by more than a person's radius.
_SOUTH_Y, _NORTH_Y = 2.7, 31.1
STUDY_WAYS = (
    ((2.7, _SOUTH_Y), (37.7, _SOUTH_Y)),
    ((2.7, _NORTH_Y), (37.7, _NORTH_Y)),
    *(((7.6, y), (33.2, y)) for y in (7.65, 15.05, 22.45)),
)
# A cell is busy when its intensity is at least this share of the map's busiest cell's.
BUSY_SHARE = 0.25
# Files the study writes besides the comparison's folder.
OUTPUT_FILES = {
    "map": "dynamics.npz",
    "map_figure": "dynamics.png",
    "drives": "drives.csv",
    "pareto": "pareto.csv",
    "pareto_figure": "pareto.png",
    "summary": "summary.json",
    "table": "table.md",
}


@stage("")
class DynamicsStudyConfig(CompareConfig):
    """The study: a comparison among people, with a map of dynamics from training runs.

    Runs continue after a contact (``recovery.continue_after_contact``), so every drive
    covers its whole path. ``planner.dynamics_map`` stays empty: the study builds the map;
    ``planner.dynamics_weight`` (default 4, as the risk weight) is the weight of the
    ``risk_dynamics`` paths of the comparison.

    Args:
        train_seeds: Seeds of the training drives (kept apart from the test seeds
            ``0 .. seeds - 1``).
        map_resolution_m: Cell side of the map of dynamics (m).
        dynamics_weights: The Pareto's weights of the map's cost, besides
            ``planner.dynamics_weight``.
        error_threshold_m: A step with a larger error is a failure for the ROC-AUC (m).
    """

    recovery: RecoveryConfig = field(
        default_factory=lambda: RecoveryConfig(continue_after_contact=True)
    )
    actors: ActorsSpec = field(default_factory=lambda: ActorsSpec(people=30, paths=STUDY_WAYS))
    planner: PlannerSpec = field(default_factory=lambda: PlannerSpec(dynamics_weight=4.0))
    train_seeds: tuple[NonNegativeInt, ...] = (100, 101)
    map_resolution_m: PositiveFloat = 1.0
    dynamics_weights: tuple[NonNegativeFloat, ...] = (1.0, 16.0)
    error_threshold_m: PositiveFloat = 0.3


@dataclass(frozen=True)
class DriveRow:
    """One drive of the study (a line of ``drives.csv``)."""

    pair: str
    planner: str
    dynamics_weight: float
    seed: int
    path_length_m: float
    ape_rmse_m: float
    ape_max_m: float
    intrusion_time_s: float
    person_collisions: int
    min_person_distance_m: float
    busy_time_s: float
    mean_occlusion: float
    outcome: str


@dataclass(frozen=True)
class ParetoPoint:
    """One planner (and weight) over every pair and seed (a line of ``pareto.csv``)."""

    planner: str
    dynamics_weight: float
    length_overhead: float
    intrusion_time_s: float
    person_collisions: float
    busy_time_s: float
    ape_rmse_m: float


@dataclass(frozen=True)
class Prediction:
    """How one per-step score ranks the steps of every drive by their error."""

    score: str
    spearman_rho: float
    spearman_p: float
    auroc: float
    n_steps: int
    n_positive: int


@dataclass(frozen=True)
class GrangerSummary:
    """Occlusion -> error Granger tests over the drives (one test per drive)."""

    drives_tested: int
    drives_untestable: int
    drives_causing: int
    drives_reverse_causing: int


@dataclass(frozen=True)
class DynamicsStudy:
    """Everything the study produced."""

    config: DynamicsStudyConfig
    mod: MapOfDynamics
    training_xy: np.ndarray
    comparison: Comparison
    drives: tuple[DriveRow, ...]
    pareto: tuple[ParetoPoint, ...]
    predictions: tuple[Prediction, ...]
    granger: GrangerSummary


def run_dynamics_study(
    config: DynamicsStudyConfig,
    out: Path,
    progress: Progress | None = None,
    cache_dir: str | Path | None = None,
) -> DynamicsStudy:
    """Train, map, compare, sweep the weight and score the occlusion layer (see the module
    docstring); the map is written to ``out`` first (the planners read it from there).

    Raises:
        InputError: ``planner.dynamics_map`` given (the study builds it), or as
            :func:`~testbed.studies.compare.run_comparison`.
    """
    if config.planner.dynamics_map is not None:
        raise InputError("the study builds its own map of dynamics", field="planner.dynamics_map")
    world = cache.world(config.world)
    grid = cache.grid(config.world, config.grid_resolution_m)
    ends = comparison_pairs(config, world, grid)
    plans = plan_pairs(config, ends, progress, cache_dir)
    jobs = [(p, seed) for seed in config.train_seeds for p in plans]
    logged = []
    for n, (p, seed) in enumerate(jobs):  # step 1
        result = drive(config, p, "shortest", seed, world, grid).result
        logged.append((result.t_s, result.actors))
        if progress is not None:
            progress("train", n + 1, len(jobs))
    mod = map_from_runs(logged, config.map_resolution_m, world.bounds)  # step 2
    out.mkdir(parents=True, exist_ok=True)
    map_path = save_npz(out / OUTPUT_FILES["map"], mod)
    with_map = dataclasses.replace(
        config, planner=dataclasses.replace(config.planner, dynamics_map=str(map_path))
    )
    comparison = run_comparison(with_map, progress, cache_dir)  # step 3
    occ = cache.occlusion(
        config.world,
        config.grid_resolution_m,
        config.lidar,
        config.costmap.layer,
        str(map_path),
        cache_dir,
    )
    drives = [(d, config.planner.dynamics_weight) for d in comparison.drives]
    for n, w in enumerate(config.dynamics_weights):  # step 4
        swept = dataclasses.replace(
            with_map, planner=dataclasses.replace(with_map.planner, dynamics_weight=w)
        )
        for p in plan_pairs(swept, ends, None, cache_dir):
            drives += [
                (drive(swept, p, DYNAMICS_KIND, seed, world, grid), w)
                for seed in range(config.seeds)
            ]
        if progress is not None:
            progress("pareto", n + 1, len(config.dynamics_weights))
    rows = tuple(_drive_row(d, w, mod, occ) for d, w in drives)
    alignability = load_or_build(grid, config.lidar, cache_dir=cache_dir).map
    predictions, granger = _predict(comparison.drives, occ, alignability, config)  # step 5
    return DynamicsStudy(
        config,
        mod,
        np.concatenate([a.people_xy.reshape(-1, 2) for _, a in logged]),
        comparison,
        rows,
        pareto_points(rows),
        predictions,
        granger,
    )


def _drive_row(d: Drive, weight: float, mod: MapOfDynamics, occ: AlignabilityMap) -> DriveRow:
    """The study's row of one drive."""
    s = d.result.summary()
    xy = d.result.pose_true[:, :2]
    dt = np.diff(d.result.t_s, append=d.result.t_s[-1])
    rate = np.nan_to_num(mod.intensity, nan=0.0)
    cells, inside = mod.cells_of(xy)
    busy = inside & (rate[cells[:, 0], cells[:, 1]] >= BUSY_SHARE * rate.max()) & (rate.max() > 0)
    path = np.asarray(d.config.path_xy, dtype=float)
    return DriveRow(
        pair=d.pair,
        planner=d.planner,
        dynamics_weight=weight if d.planner == DYNAMICS_KIND else 0.0,
        seed=d.seed,
        path_length_m=float(segment_lengths(path).sum()),
        ape_rmse_m=s.ape_rmse_m,
        ape_max_m=s.ape_max_m,
        intrusion_time_s=(s.intimate_time_s or 0.0) + (s.personal_time_s or 0.0),
        person_collisions=s.person_collisions or 0,
        min_person_distance_m=(
            math.nan if s.min_person_distance_m is None else s.min_person_distance_m
        ),
        busy_time_s=float(dt[busy].sum()),
        mean_occlusion=float(occ.value_at(OCCLUSION, xy).mean()),
        outcome=s.outcome,
    )


def pareto_points(rows: tuple[DriveRow, ...]) -> tuple[ParetoPoint, ...]:
    """Means over pairs and seeds per (planner, weight); length overhead over the shortest
    path of the same pair, averaged over the pairs."""
    shortest = {r.pair: r.path_length_m for r in rows if r.planner == "shortest"}
    keys = list(dict.fromkeys((r.planner, r.dynamics_weight) for r in rows))
    out = []
    for planner, weight in keys:
        group = [r for r in rows if (r.planner, r.dynamics_weight) == (planner, weight)]
        out.append(
            ParetoPoint(
                planner=planner,
                dynamics_weight=weight,
                length_overhead=float(
                    np.mean([r.path_length_m / shortest[r.pair] - 1.0 for r in group])
                ),
                intrusion_time_s=float(np.mean([r.intrusion_time_s for r in group])),
                person_collisions=float(np.mean([r.person_collisions for r in group])),
                busy_time_s=float(np.mean([r.busy_time_s for r in group])),
                ape_rmse_m=float(np.mean([r.ape_rmse_m for r in group])),
            )
        )
    return tuple(out)


def _predict(
    drives: tuple[Drive, ...],
    occ: AlignabilityMap,
    alignability: AlignabilityMap,
    config: DynamicsStudyConfig,
) -> tuple[tuple[Prediction, ...], GrangerSummary]:
    """Step 5: per-step scores against the error, pooled over the drives; Granger per drive."""
    ramp = CostmapConfig().ramp(config.costmap.layer)
    scores: dict[str, list[np.ndarray]] = {"occlusion": [], "alignability_cost": [], COMBINED: []}
    errors, tested, untestable, causing, reverse = [], 0, 0, 0, 0
    for d in drives:
        xy = d.result.pose_true[:, :2]
        o = occ.value_at(OCCLUSION, xy)
        scores["occlusion"].append(o)
        scores["alignability_cost"].append(ramp(alignability.value_at(config.costmap.layer, xy)))
        scores[COMBINED].append(occ.value_at(COMBINED, xy))
        errors.append(d.result.error_m)
        travelled = np.concatenate([[0.0], np.cumsum(segment_lengths(d.result.pose_true))])
        try:
            with warnings.catch_warnings():  # short series: rank-deficient VAR designs
                warnings.filterwarnings("ignore", module="statsmodels")
                g = granger_test(o, d.result.error_m, d.result.t_s, travelled)
        except InputError:
            untestable += 1
            continue
        tested += 1
        causing += g.causes
        reverse += g.reverse_p_value < g.alpha
    error = np.concatenate(errors)
    predictions = []
    for name, values in scores.items():
        v = np.concatenate(values)
        ps = predictive_scores(v, error, False, config.error_threshold_m)
        predictions.append(
            Prediction(name, ps.spearman_rho, ps.spearman_p, ps.auroc, len(v), ps.n_positive)
        )
    return tuple(predictions), GrangerSummary(tested, untestable, causing, reverse)


def table(study: DynamicsStudy) -> str:
    """The study's Markdown tables: the Pareto points, the paired tests and the scores."""
    lines = [
        "| planner | dynamics weight | length overhead | APE rmse (m) | intrusion (s) "
        "| contact steps | busy cells (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in study.pareto:
        lines.append(
            f"| {p.planner} | {p.dynamics_weight:g} | {p.length_overhead:+.1%} "
            f"| {p.ape_rmse_m:.3f} | {p.intrusion_time_s:.1f} | {p.person_collisions:.1f} "
            f"| {p.busy_time_s:.1f} |"
        )
    stats = study.comparison.stats()
    lines += ["", "Paired one-sided tests over (pair, seed) at the main weight:", ""]
    if stats.social is not None:
        for kind, tests in stats.social.paired_tests.items():
            for metric, t in tests.items():
                lines.append(_test_line(f"{metric}: {kind} > {stats.social.reference}", t))
    if stats.risk_dynamics is not None:
        for metric, t in stats.risk_dynamics.paired_tests_risk_aware_minus_risk_dynamics.items():
            lines.append(_test_line(f"{metric}: risk_aware > risk_dynamics", t))
    lines += [
        "",
        f"Per-step scores against the error (> {study.config.error_threshold_m:g} m):",
        "",
        "| score | Spearman rho | ROC-AUC | steps | steps over |",
        "|---|---|---|---|---|",
    ]
    for q in study.predictions:
        lines.append(
            f"| {q.score} | {q.spearman_rho:+.3f} | {q.auroc:.3f} | {q.n_steps} | {q.n_positive} |"
        )
    g = study.granger
    lines += [
        "",
        f"Granger occlusion -> error: {g.drives_causing} of {g.drives_tested} drives "
        f"(error -> occlusion: {g.drives_reverse_causing}; {g.drives_untestable} untestable).",
    ]
    return "\n".join(lines) + "\n"


def _test_line(name: str, t: PairedTest) -> str:
    p = "-" if t.wilcoxon_p is None else f"{t.wilcoxon_p:.3g}"
    return f"- {name}: mean difference {t.mean_difference:+.3f} over {t.n}, Wilcoxon p = {p}"


def write_dynamics_study(study: DynamicsStudy, out: Path) -> dict[str, Path]:
    """``config.yaml``, the map's figure, ``drives.csv``, ``pareto.csv`` and its figure,
    ``summary.json``, ``table.md`` and the comparison's folder ``compare/``; returns the
    paths by name."""
    from testbed.figures.dynamics import plot_dynamics, plot_pareto

    out.mkdir(parents=True, exist_ok=True)
    files = {"config": write_spec(study.config, out / "config.yaml")}
    files["map"] = out / OUTPUT_FILES["map"]
    files["map_figure"] = plot_dynamics(
        study.mod,
        out / OUTPUT_FILES["map_figure"],
        "map of dynamics: training runs",
        study.training_xy[np.isfinite(study.training_xy).all(1)],
    )
    files["drives"] = write_csv(
        out / OUTPUT_FILES["drives"], [dataclasses.asdict(r) for r in study.drives]
    )
    files["pareto"] = write_csv(
        out / OUTPUT_FILES["pareto"], [dataclasses.asdict(p) for p in study.pareto]
    )
    files["pareto_figure"] = plot_pareto(
        [p.planner for p in study.pareto],
        [p.dynamics_weight for p in study.pareto],
        [p.length_overhead for p in study.pareto],
        [p.intrusion_time_s for p in study.pareto],
        out / OUTPUT_FILES["pareto_figure"],
    )
    files["compare"] = save_comparison(study.comparison, out / "compare")
    files["summary"] = write_json(
        out / OUTPUT_FILES["summary"],
        {
            "stats": study.comparison.stats().document(),
            "pareto": study.pareto,
            "predictions": study.predictions,
            "granger": study.granger,
        },
    )
    files["table"] = out / OUTPUT_FILES["table"]
    files["table"].write_text(table(study))
    return files
