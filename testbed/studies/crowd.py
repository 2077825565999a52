"""The crowd study: how much do people in the aisles hurt MCL, and which sensor model helps?

The robot drives the warehouse's route on MCL's estimate while people walk the six aisles
and the two cross aisles (both directions, the social-force crowd of
:mod:`testbed.sim.actors`), for each people count, lidar range, sensor model and seed:

- sensor models (nav2 AMCL's names): ``likelihood_field`` (nav2's default), ``beam``
  (``laser_model_type: beam`` with nav2's ``z_short`` 0.05 and ``lambda_short`` 0.1) and
  ``beamskip`` (the likelihood field with ``do_beamskip``);
- per run: APE rmse, the lost episodes (maximal stretches of steps with error above
  ``lost_m``), the outcome, the robot-on-person collisions and the smallest distance to a
  person (runs continue after a contact, so every run covers the same time).

Claims are paired over seeds: a seed gives the same noise streams and the same initial
crowd in every cell, so a difference of two cells of one seed is the option's or the
density's effect on that draw. :func:`paired` gives the mean paired difference and how
many seeds it has the sign of. :func:`run_crowd_study` drives everything (optionally in
worker processes); :func:`write_crowd_study` writes ``runs.csv`` and ``table.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from pydantic import field_validator

from testbed.control.pure_pursuit import PursuitConfig
from testbed.control.recoveries import RecoveryConfig
from testbed.experiments.results import write_spec
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig, experiment_part
from testbed.sim.actor_config import ActorsSpec
from testbed.studies.map_quality import write_csv
from worlds.config import Count, NonNegativeFloat, NonNegativeInt, PositiveFloat, stage

# The sensor models compared, as changes to the spec's ``mcl`` section.
MODELS: dict[str, dict[str, object]] = {
    "likelihood_field": {},
    "beam": {"laser_model_type": "beam"},
    "beamskip": {"do_beamskip": True},
}

# The shipped warehouse's six aisles (west to east, 7.6 m to 33.2 m) and its two cross
# aisles (x = 7.6 m and 33.2 m, from the first aisle to the sixth); every one clear of the
# shelves and pallets by more than a person's radius.
_AISLES_Y = (7.65, 11.35, 15.05, 18.75, 22.45, 26.15)
WAREHOUSE_WAYS = (
    *(((7.6, y), (33.2, y)) for y in _AISLES_Y),
    ((7.6, _AISLES_Y[0]), (7.6, _AISLES_Y[-1])),
    ((33.2, _AISLES_Y[0]), (33.2, _AISLES_Y[-1])),
)


@stage("")
class CrowdStudyConfig(ExperimentConfig):
    """The crowd study: the spec's world and route, driven once per cell and seed.

    ``seed`` stays empty (set per run), ``lidar.max_range_m`` is replaced by each of
    ``lidar_ranges_m`` and ``actors.people`` by each of ``people``; the actors walk the
    warehouse's aisles unless ``actors.paths`` says otherwise.

    Args:
        people: People counts compared.
        lidar_ranges_m: Lidar ranges compared (m): the source study's 6 m and the full 30 m.
        models: Sensor models compared (keys of :data:`MODELS`).
        seeds: One run per seed and cell.
        lost_m: A step with a larger position error is lost (m).
        workers: Processes driving runs side by side (1: in this process).
    """

    seed: None = None
    control: PursuitConfig = field(default_factory=lambda: PursuitConfig(max_time_s=120.0))
    recovery: RecoveryConfig = field(
        default_factory=lambda: RecoveryConfig(continue_after_contact=True)
    )
    actors: ActorsSpec = field(default_factory=lambda: ActorsSpec(paths=WAREHOUSE_WAYS))
    people: tuple[NonNegativeInt, ...] = (0, 10, 20, 40)
    lidar_ranges_m: tuple[PositiveFloat, ...] = (6.0, 30.0)
    models: tuple[str, ...] = tuple(MODELS)
    seeds: tuple[NonNegativeInt, ...] = (0, 1, 2, 3, 4)
    lost_m: NonNegativeFloat = 1.0
    workers: Count = 1

    @field_validator("models")
    @classmethod
    def _known_models(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        unknown = [m for m in value if m not in MODELS]
        if unknown or not value:
            raise ValueError(f"unknown model {unknown}; use some of {', '.join(MODELS)}")
        return value


@dataclass(frozen=True)
class CrowdRun:
    """One run of the study (a row of ``runs.csv``)."""

    lidar_range_m: float
    people: int
    model: str
    seed: int
    ape_rmse_m: float
    ape_max_m: float
    lost_episodes: int
    lost_time_s: float
    outcome: str
    distance_m: float
    person_collisions: int
    min_person_distance_m: float


def lost_episodes(error_m: NDArray[np.float64], lost_m: float) -> int:
    """Maximal stretches of consecutive steps whose error exceeds ``lost_m``."""
    lost = np.asarray(error_m) > lost_m
    return int(np.count_nonzero(lost[1:] & ~lost[:-1]) + int(lost[:1].sum()))


def cell_config(
    config: CrowdStudyConfig, lidar_range_m: float, people: int, model: str, seed: int
) -> ExperimentConfig:
    """The experiment of one cell and seed."""
    return experiment_part(
        config,
        seed=seed,
        lidar=dataclasses.replace(config.lidar, max_range_m=lidar_range_m),
        mcl=dataclasses.replace(config.mcl, **MODELS[model]),
        actors=dataclasses.replace(config.actors, people=people),
    )


def drive_cell(
    config: CrowdStudyConfig, lidar_range_m: float, people: int, model: str, seed: int
) -> CrowdRun:
    """Drive one cell and seed and score it."""
    result = run_experiment(cell_config(config, lidar_range_m, people, model, seed))
    summary = result.summary()
    dt = float(np.median(np.diff(result.t_s))) if len(result.t_s) > 1 else 0.0
    return CrowdRun(
        lidar_range_m=lidar_range_m,
        people=people,
        model=model,
        seed=seed,
        ape_rmse_m=summary.ape_rmse_m,
        ape_max_m=summary.ape_max_m,
        lost_episodes=lost_episodes(result.error_m, config.lost_m),
        lost_time_s=float((result.error_m > config.lost_m).sum() * dt),
        outcome=summary.outcome,
        distance_m=summary.distance_m,
        person_collisions=summary.person_collisions or 0,
        min_person_distance_m=(
            math.nan if summary.min_person_distance_m is None else summary.min_person_distance_m
        ),
    )


def cells(config: CrowdStudyConfig) -> list[tuple[float, int, str, int]]:
    """Every (lidar range, people, model, seed) of the study, seed innermost."""
    return [
        (r, n, m, s)
        for r in config.lidar_ranges_m
        for n in config.people
        for m in config.models
        for s in config.seeds
    ]


def run_crowd_study(
    config: CrowdStudyConfig, done: Callable[[CrowdRun], None] | None = None
) -> list[CrowdRun]:
    """Drive every cell and seed (in ``workers`` processes); ``done`` sees each run."""
    todo = cells(config)
    runs = []
    if config.workers == 1:
        for cell in todo:
            runs.append(drive_cell(config, *cell))
            if done is not None:
                done(runs[-1])
        return runs
    with ProcessPoolExecutor(config.workers) as pool:
        for run in pool.map(drive_cell, [config] * len(todo), *zip(*todo, strict=True)):
            runs.append(run)
            if done is not None:
                done(run)
    return runs


@dataclass(frozen=True)
class Paired:
    """A paired difference over seeds: ``b - a`` per seed."""

    mean: float
    lower: int  # seeds where b < a
    higher: int  # seeds where b > a
    seeds: int


def paired(runs: Iterable[CrowdRun], a: dict, b: dict, metric: str = "ape_rmse_m") -> Paired:
    """``b - a`` of ``metric`` over the seeds both cells ran (cells given as field values)."""

    def pick(cell: dict) -> dict[int, float]:
        return {
            r.seed: getattr(r, metric)
            for r in runs
            if all(getattr(r, k) == v for k, v in cell.items())
        }

    va, vb = pick(a), pick(b)
    common = sorted(set(va) & set(vb))
    diff = np.array([vb[s] - va[s] for s in common])
    mean = float(diff.mean()) if len(diff) else math.nan
    return Paired(mean, int((diff < 0).sum()), int((diff > 0).sum()), len(common))


def table(runs: list[CrowdRun], config: CrowdStudyConfig) -> str:
    """The study's Markdown table (means over seeds) and its paired claims."""
    lines = [
        "| lidar (m) | people | model | APE rmse (m) | lost episodes | lost time (s) "
        "| person collisions | min person dist (m) | seeds |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    claims = []
    for r in config.lidar_ranges_m:
        for n in config.people:
            for m in config.models:
                cell = [x for x in runs if (x.lidar_range_m, x.people, x.model) == (r, n, m)]
                if not cell:
                    continue
                dist = [
                    x.min_person_distance_m for x in cell if math.isfinite(x.min_person_distance_m)
                ]
                lines.append(
                    f"| {r:g} | {n} | {m} | {np.mean([x.ape_rmse_m for x in cell]):.3f} "
                    f"| {np.mean([x.lost_episodes for x in cell]):.1f} "
                    f"| {np.mean([x.lost_time_s for x in cell]):.1f} "
                    f"| {np.mean([x.person_collisions for x in cell]):.1f} "
                    f"| {(min(dist) if dist else math.nan):.2f} | {len(cell)} |"
                )
        top, bottom = max(config.people), min(config.people)
        rise = paired(runs, _cell(r, bottom, "likelihood_field"), _cell(r, top, "likelihood_field"))
        claims.append(
            f"- {r:g} m lidar, likelihood field, {top} vs {bottom} people: mean paired change "
            f"{rise.mean:+.3f} m, higher on {rise.higher} of {rise.seeds} seeds"
        )
        for m in config.models:
            if m == "likelihood_field":
                continue
            gain = paired(runs, _cell(r, top, "likelihood_field"), _cell(r, top, m))
            claims.append(
                f"- {r:g} m lidar, {top} people, {m} vs likelihood field: mean paired change "
                f"{gain.mean:+.3f} m, lower on {gain.lower} of {gain.seeds} seeds"
            )
    return "\n".join([*lines, "", "Paired over seeds:", "", *claims]) + "\n"


def _cell(lidar_range_m: float, people: int, model: str) -> dict[str, object]:
    return {"lidar_range_m": lidar_range_m, "people": people, "model": model}


def write_crowd_study(runs: list[CrowdRun], config: CrowdStudyConfig, out: Path) -> list[Path]:
    """``config.yaml``, ``runs.csv`` and ``table.md`` in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    files = [write_spec(config, out / "config.yaml")]
    files.append(write_csv(out / "runs.csv", [dataclasses.asdict(r) for r in runs]))
    path = out / "table.md"
    path.write_text(table(runs, config))
    files.append(path)
    return files
