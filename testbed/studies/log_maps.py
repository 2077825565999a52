"""Maps of CARMEN laser logs, clean and with a mapping defect whose cells are known.

:func:`log_maps` reads a corrected log (:mod:`worlds.carmen`), builds the occupancy grid
of its scans at the logged poses (:func:`quality.maps.build.build_grid`) and, for a
defect, rebuilds it on the same frame from corrupted poses
(:func:`quality.maps.build.corrupt_poses`); the ground truth is the cells whose state
differs (:func:`quality.maps.build.defect_mask`). :func:`write_log_maps` is
``testbed map-build``: it writes the map(s) as ROS ``map_server`` YAML + PGM, the defect
mask as a PNG (white = defect, top row first as in map images), ``defect.json`` (what
was corrupted) and the resolved ``config.yaml``. :func:`defect_observability` measures
how much of each defect a map-only method could see (:mod:`quality.maps.observability`;
``scripts/map_defect_observability.py``).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from quality.maps.build import (
    POSE_DEFECTS,
    MapBuildConfig,
    PoseCorruption,
    PoseDefectConfig,
    build_grid,
    corrupt_poses,
    defect_mask,
    grid_frame,
)
from quality.maps.defects import evaluation_domain, score_cells
from quality.maps.observability import (
    error_groups,
    mixed_cells,
    observable_cells,
    oracle_average_precision,
    wall_strata,
)
from testbed.experiments.results import write_spec
from worlds.carmen import CarmenLog, read_carmen
from worlds.config import Integer, stage
from worlds.errors import InputError
from worlds.grid import OccupancyGrid


@stage("map_build_run")
class MapBuildRun:
    """One ``map-build`` run: how the map is built and how its poses are corrupted.

    Args:
        build: Log-odds mapping parameters.
        defect: Size and place of the pose corruption.
        seed: Seeds the corruption (place, direction, size).
    """

    build: MapBuildConfig = dataclasses.field(default_factory=MapBuildConfig)
    defect: PoseDefectConfig = dataclasses.field(default_factory=PoseDefectConfig)
    seed: Integer = 0


@dataclass(frozen=True, eq=False)
class LogMaps:
    """The clean map of a log and, if asked for, one with a mapping defect.

    Args:
        name: The log's name.
        clean: The map at the logged poses.
        damaged: The map at the corrupted poses (same frame), or ``None``.
        mask: ``(H, W)`` bool cells that differ, or ``None``.
        corruption: What was corrupted, or ``None``.
        poses: ``(K, 3)`` the corrupted poses the damaged map was built at, or ``None``.
    """

    name: str
    clean: OccupancyGrid
    damaged: OccupancyGrid | None = None
    mask: NDArray[np.bool_] | None = None
    corruption: PoseCorruption | None = None
    poses: NDArray[np.float64] | None = None


def log_maps(
    path: str | Path,
    defects: tuple[str, ...] = (),
    run: MapBuildRun | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[LogMaps]:
    """Build a log's clean map and one damaged map per defect.

    Args:
        path: A CARMEN log (plain or ``.gz``).
        defects: Mapping defects (:data:`quality.maps.build.POSE_DEFECTS`); each gets its own
            random stream from ``(run.seed, its position)``.
        run: Mapping and corruption parameters.
        progress: ``progress(done, total)`` scans over all the builds.

    Returns:
        ``[clean]`` without defects, else one :class:`LogMaps` per defect (all with the
        same clean map).

    Raises:
        InputError: An unreadable, empty or truncated log, one without laser lines, an
            unknown defect, or a log too short for a defect.
    """
    run = run or MapBuildRun()
    streams = [(d, np.random.default_rng([run.seed, i])) for i, d in enumerate(defects)]
    return _build_maps(read_carmen(path), streams, run, progress)


def training_maps(
    path: str | Path,
    seeds: Sequence[int],
    run: MapBuildRun | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[LogMaps]:
    """A log's maps with each mapping defect at each seed: the detector's training set.

    Seed ``s`` draws defect ``i`` of :data:`~quality.maps.build.POSE_DEFECTS` from the
    stream ``(s, i)``, as :func:`log_maps` with ``run.seed = s`` would; the clean map is
    built once.

    Returns:
        One :class:`LogMaps` per seed and defect, seeds in order.

    Raises:
        InputError: As :func:`log_maps`; no seeds.
    """
    if not len(seeds):
        raise InputError("no seeds to corrupt the training log with", field="seeds")
    streams = [
        (d, np.random.default_rng([seed, i])) for seed in seeds for i, d in enumerate(POSE_DEFECTS)
    ]
    return _build_maps(read_carmen(path), streams, run or MapBuildRun(), progress)


@dataclass(frozen=True)
class DefectObservability:
    """How much of one mapping defect a map-only method could see
    (:mod:`quality.maps.observability`), and the AP that allows.

    Args:
        log: The log's name.
        defect: The mapping defect.
        context_cells: ``r``: a mask cell is observable within this many cells of a mixed
            cell.
        domain_cells: Cells of the evaluation domain (known in either map).
        mask_cells: Defect cells (all in the domain).
        mixed_cells: Domain cells touched by scans of two error groups.
        observable_cells: Observable defect cells.
        oracle_ap: Expected AP of the oracle ranking the observable defect cells first,
            the rest in random order.
        oracle_ap_strata: The same with the rest ranked by stratum (the damaged map's cell
            state and distance to its nearest wall), most defect-prone stratum first.
        kinds_ap: Expected AP of ranking every cell by stratum alone (nothing observable),
            with this map's own rates: the best a score that sees only each cell's kind
            can do (:func:`quality.maps.observability.kind_prior_score` learns the rates
            from other maps instead).
        score_ap: AP of the given score (``nan`` without one), as the benchmark scores it.
        score_ap_observable: Its AP with the unobservable defect cells left out of the
            domain: how well it finds what can be found.
    """

    log: str
    defect: str
    context_cells: float
    domain_cells: int
    mask_cells: int
    mixed_cells: int
    observable_cells: int
    oracle_ap: float
    oracle_ap_strata: float
    kinds_ap: float
    score_ap: float
    score_ap_observable: float

    @property
    def observable_share(self) -> float:
        """Share of the defect cells that are observable."""
        return self.observable_cells / self.mask_cells if self.mask_cells else float("nan")


def defect_observability(
    path: str | Path,
    run: MapBuildRun | None = None,
    context_cells: Sequence[float] = (0.0,),
    score: Callable[[OccupancyGrid], NDArray[np.floating]] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[DefectObservability]:
    """Observable share and oracle AP of a log's mapping defects, as the benchmark has them.

    Builds the log's maps as :func:`log_maps` with both defects of
    :data:`~quality.maps.build.POSE_DEFECTS` (so seed ``run.seed`` gives the benchmark's
    defects), casts the damaged maps' beams once more by error group
    (:func:`quality.maps.observability.mixed_cells`) and scores the oracle.

    Args:
        path: A CARMEN log.
        run: Mapping and corruption parameters.
        context_cells: The context radii ``r`` to report, one row per defect and radius.
        score: A map-only score ``(H, W)`` of a damaged map (for example a detector's
            ``score_map``), placed against the oracle; ``None`` none.
        progress: ``progress(done, total)`` scans over the builds (not the group casts).

    Returns:
        One row per defect and context radius, defects in order.

    Raises:
        InputError: As :func:`log_maps`.
    """
    run = run or MapBuildRun()
    log = read_carmen(path)
    streams = [(d, np.random.default_rng([run.seed, i])) for i, d in enumerate(POSE_DEFECTS)]
    rows = []
    for m in _build_maps(log, streams, run, progress):  # a loop over the two defects
        if m.damaged is None or m.mask is None or m.corruption is None or m.poses is None:
            continue
        groups = error_groups(m.corruption, len(log), run.build)
        frame = (np.asarray(m.damaged.origin), m.damaged.shape)
        mixed = mixed_cells(log.scans, m.poses, groups, run.build, frame)
        domain = evaluation_domain(m.clean, m.damaged)
        strata = wall_strata(m.damaged)[domain]
        kinds_ap = oracle_average_precision(m.mask[domain], np.zeros(len(strata), bool), strata)
        score_map = None if score is None else score(m.damaged)
        for r in context_cells:  # a loop over the few radii
            observable = observable_cells(m.mask, mixed, r)
            ap = ap_observable = float("nan")
            if score_map is not None:
                ap = score_cells(score_map, m.mask, domain).average_precision
                found = domain & ~(m.mask & ~observable)
                ap_observable = score_cells(score_map, m.mask, found).average_precision
            rows.append(
                DefectObservability(
                    m.name,
                    m.corruption.defect,
                    float(r),
                    int(domain.sum()),
                    int(m.mask.sum()),
                    int((mixed & domain).sum()),
                    int(observable.sum()),
                    oracle_average_precision(m.mask[domain], observable[domain]),
                    oracle_average_precision(m.mask[domain], observable[domain], strata),
                    kinds_ap,
                    ap,
                    ap_observable,
                )
            )
    return rows


def _build_maps(
    log: CarmenLog,
    streams: Sequence[tuple[str, np.random.Generator]],
    run: MapBuildRun,
    progress: Callable[[int, int], None] | None,
) -> list[LogMaps]:
    """The clean map of a log and one damaged map per ``(defect, random stream)``."""
    poses = log.poses()
    # Corrupt first: an unknown defect fails before any casting.
    corrupted = [corrupt_poses(poses, d, rng, run.defect) for d, rng in streams]
    total = len(log) * (1 + len(streams))
    done = 0

    def step(n: int, _total: int) -> None:
        if progress is not None:
            progress(done + n, total)

    frame = grid_frame(log.scans, poses, run.build)
    clean = build_grid(log.scans, poses, run.build, frame, step)
    if not streams:
        return [LogMaps(log.name, clean)]
    out = []
    for bad_poses, corruption in corrupted:  # a loop over the defects
        done += len(log)
        damaged = build_grid(log.scans, bad_poses, run.build, frame, step)
        mask = defect_mask(clean, damaged)
        out.append(LogMaps(log.name, clean, damaged, mask, corruption, bad_poses))
    return out


def write_log_maps(
    path: str | Path,
    out: Path,
    defect: str | None = None,
    run: MapBuildRun | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[LogMaps, list[Path]]:
    """``testbed map-build``: build a log's map (and a damaged one) and write them.

    Writes ``<log>.yaml`` + ``.pgm`` (the clean map) and ``config.yaml``; with a defect
    also ``<log>-<defect>.yaml`` + ``.pgm``, ``<log>-<defect>-mask.png`` and
    ``<log>-<defect>.json`` (the corruption and the mask's cell count). Nothing is
    written if the log or the defect is refused.

    Returns:
        The maps and the files written.
    """
    run = run or MapBuildRun()
    maps = log_maps(path, (defect,) if defect else (), run, progress)[0]
    out.mkdir(parents=True, exist_ok=True)
    files = [maps.clean.save(out / f"{maps.name}.yaml")]
    if maps.damaged is not None and maps.mask is not None and maps.corruption is not None:
        stem = f"{maps.name}-{maps.corruption.defect}"
        files.append(maps.damaged.save(out / f"{stem}.yaml"))
        mask_path = out / f"{stem}-mask.png"
        Image.fromarray((maps.mask[::-1] * 255).astype(np.uint8)).save(mask_path)
        info = {
            **dataclasses.asdict(maps.corruption),
            "defect_cells": int(maps.mask.sum()),
            "seed": run.seed,
        }
        info_path = out / f"{stem}.json"
        info_path.write_text(json.dumps(info, indent=2) + "\n")
        files += [mask_path, info_path]
    files.append(write_spec(run, out / "config.yaml"))
    return maps, files
