"""Any localiser run offline on recorded robot data: a bag's or a laser log's odometry and scans.

The readers (:mod:`testbed.io.bags`, :mod:`testbed.io.carmen`) turn their files into one
:class:`Recorded`; :func:`replay` feeds it to the spec's localiser and writes a results
folder. Every odometry pose is fed to the localiser, then every scan stamped at or after
it, in stamp order (the newest odometry pose goes with the scan). The lidar's mount comes
from the data (a bag's tf) when it has one, else from ``lidar.mount``.

The start pose: the caller's, the data's (a bag's ``/initialpose``, its first ground
truth), or found by global localisation (:func:`global_start`): MCL with
:data:`~testbed.localisation.config.GLOBAL_LOCALISATION` over the first scans, its final
estimate carried back to the first scan by odometry (the chosen start is reported).

With ground truth the usual results folder (APE and the rest); with relations
(:mod:`testbed.io.relations`) their metric in ``relations.json``; without ground truth
``config.yaml``, ``estimate.tum``, and the scan-to-map agreement along the run
(:mod:`testbed.io.agreement`: ``agreement.csv``, ``summary.json`` with a null APE and the
outcome, ``tracked`` or ``lost_map``, and ``run.png``). Either way the introspection
monitor (:func:`monitor_log`) scores the estimates: its risk and the alignability at the
estimate go into ``agreement.csv``, or with ground truth into the run's series.
``replay.json`` holds the throughput (scans/s, real-time factor) and the start.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from testbed.experiments.records import RunResult
from testbed.experiments.results import save_results, write_spec
from testbed.experiments.runner import MonitorLog, build_monitor, evaluate_steps, localiser_rng
from testbed.experiments.spec import ExperimentConfig
from testbed.io.agreement import Agreement, scan_agreement, write_agreement
from testbed.localisation.config import GLOBAL_LOCALISATION
from testbed.localisation.protocol import CarriedEstimate, Localiser, particle_count
from testbed.localisation.registry import make_localiser
from testbed.loop import LoopStep
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec, Scan
from worlds.records import frozen_array
from worlds.se2 import compose, relative

# A truth pose further than this from a scan's stamp does not score it (s).
TRUTH_TOLERANCE_S = 0.05
# Scans global localisation runs over before its estimate is taken as the start.
GLOBAL_SCANS = 150


@dataclass(frozen=True, eq=False)
class Recorded:
    """Robot data as a replay reads it, whatever the file.

    Args:
        source: The file or folder it came from (named in errors).
        scans: Scans in stamp order, in the lidar's frame.
        odom_t_s: ``(K,)`` odometry stamps, ascending (s).
        odom: ``(K, 3)`` odometry poses, odometry frame.
        truth_t_s: ``(G,)`` ground-truth stamps, or ``None``.
        truth: ``(G, 3)`` ground-truth poses, map frame, or ``None``.
        start: ``(3,)`` start pose the data gives (an initial pose message), or ``None``.
        start_cov: ``(3, 3)`` its covariance, or ``None`` (the spec's ``init_std``).
        mount: ``(3,)`` the lidar's pose in the base frame the data gives (tf), or ``None``.
        duration_s: The recording's own duration (s), for the real-time factor.
    """

    source: Path
    scans: tuple[Scan, ...]
    odom_t_s: NDArray[np.float64]
    odom: NDArray[np.float64]
    truth_t_s: NDArray[np.float64] | None = None
    truth: NDArray[np.float64] | None = None
    start: NDArray[np.float64] | None = None
    start_cov: NDArray[np.float64] | None = None
    mount: NDArray[np.float64] | None = None
    duration_s: float = 0.0


@dataclass(frozen=True)
class Replay:
    """A localiser replayed on recorded data.

    Args:
        result: The run (``None`` without ground truth).
        t_s: ``(T,)`` scan stamps (s).
        pose_est: ``(T, 3)`` estimates at the scans, map frame.
        cov: ``(T, 3, 3)`` covariances.
        folder: The results folder written.
        start: ``(3,)`` the start pose used, and how it was chosen (``start_from``:
            ``given``, ``data``, ``truth`` or ``global``).
        wall_s: Wall-clock time of the localiser's pass (s).
        duration_s: The data's own duration (s).
        lidar: The lidar replayed with (the spec's, with the mount used).
        grid: The map replayed in.
        scan_angles_rad: ``(B,)`` the beam angles of the data's first scan.
        relations: The relations metric (:func:`testbed.io.relations.relations_metric`'s
            record as a dict), or ``None``.
        agreement: Scan-to-map agreement along the run (:mod:`testbed.io.agreement`).
        monitor: The introspection monitor along the run (:func:`monitor_log`).
    """

    result: RunResult | None
    t_s: NDArray[np.float64]
    pose_est: NDArray[np.float64]
    cov: NDArray[np.float64]
    folder: Path
    start: NDArray[np.float64]
    start_from: str
    wall_s: float
    duration_s: float
    lidar: LidarSpec
    grid: OccupancyGrid
    scan_angles_rad: NDArray[np.float64]
    relations: dict | None = None
    agreement: Agreement | None = None
    monitor: MonitorLog | None = None

    @property
    def scans_per_s(self) -> float:
        """Replay throughput: scans per wall-clock second."""
        return len(self.t_s) / self.wall_s if self.wall_s > 0 else math.inf

    @property
    def real_time_factor(self) -> float:
        """The data's duration over the replay's wall-clock time."""
        return self.duration_s / self.wall_s if self.wall_s > 0 else math.inf


def with_mount(
    config: ExperimentConfig, data: Recorded, mount: ArrayLike | None
) -> ExperimentConfig:
    """The spec with the lidar's mount: ``mount`` if given, else the data's, else the spec's."""
    chosen = data.mount if mount is None else np.asarray(mount, dtype=float).reshape(3)
    if chosen is None:
        return config
    lidar = replace(config.lidar, mount=tuple(float(v) for v in chosen))
    return replace(config, lidar=lidar)


def _paired(data: Recorded) -> list[tuple[Scan, list[NDArray[np.float64]]]]:
    """Each scan that has odometry before it, with the odometry poses that arrived up to it
    (the last is the scan's; an empty list carries the previous one)."""
    ends = np.searchsorted(data.odom_t_s, [s.stamp_s for s in data.scans], side="right")
    out = []
    k = 0
    for scan, end in zip(data.scans, ends, strict=True):
        if end == 0:
            continue  # no odometry yet
        out.append((scan, list(data.odom[k:end])))
        k = max(k, int(end))
    return out


def global_start(
    data: Recorded, config: ExperimentConfig, grid: OccupancyGrid, scans: int = GLOBAL_SCANS
) -> NDArray[np.float64]:
    """``(3,)`` the pose at the first scan found by global localisation.

    MCL with :data:`~testbed.localisation.config.GLOBAL_LOCALISATION` (its beams and motion
    noise, the spec's likelihood field) starts uniform over the free cells, runs over the first
    ``scans`` scans, and its estimate there is carried back to the first scan by odometry.
    """
    from testbed.localisation.mcl import MonteCarloLocalizer

    keep = ("z_hit", "z_rand", "sigma_hit", "laser_likelihood_max_dist")
    mcl_config = replace(GLOBAL_LOCALISATION, **{k: getattr(config.mcl, k) for k in keep})
    mcl = MonteCarloLocalizer(grid, config.lidar, mcl_config, rng=localiser_rng(config.seed))
    mcl.init_global()
    pairs = _paired(data)[:scans]
    odom = pairs[0][1][-1]
    first = odom
    for scan, arrived in pairs:
        odom = arrived[-1] if arrived else odom
        mcl.update(odom, scan)
    est, _ = mcl.estimate()
    return compose(est, relative(odom, first)).reshape(3)


def replay(
    data: Recorded,
    config: ExperimentConfig,
    grid: OccupancyGrid,
    out_dir: str | Path,
    initial_pose: ArrayLike | None = None,
    find_start: bool = False,
    relations: str | Path | None = None,
) -> Replay:
    """Run the spec's localiser on recorded odometry and scans; write a results folder.

    Args:
        data: The recording.
        config: Its ``localiser`` (with the built-ins' sections), ``seed``, ``lidar`` (the
            mount, when the data gives none) and ``init_std`` are used; ``world`` is the
            map's path.
        grid: The map.
        out_dir: Results folder.
        initial_pose: ``(3,)`` start pose, overriding the data's.
        find_start: Find the start by global localisation when neither ``initial_pose``
            nor the data gives one.
        relations: A ``.relations`` file of the data (:mod:`testbed.io.relations`): its
            metric on the estimates goes into ``relations.json``.

    Raises:
        InputError: No start pose, a start outside the map (a map that does not cover
            the data), no scan after the first odometry, a bad relations file or one
            whose stamps fall outside the scans'.
    """
    from testbed.io.relations import check_span, read_relations, relations_metric

    pairs = _paired(data)
    if not pairs:
        raise InputError("no scan comes at or after the first odometry pose", source=data.source)
    rel = None if relations is None else read_relations(relations)
    if rel is not None:
        check_span(rel, pairs[0][0].stamp_s, pairs[-1][0].stamp_s, relations)
    start, cov, start_from = _start(data, config, grid, initial_pose, find_start)
    if not grid.in_bounds(grid.world_to_cell(start[:2]))[()]:
        w, h = grid.size_m
        raise InputError(
            f"the start ({start[0]:.2f}, {start[1]:.2f}) from the {start_from} pose lies outside "
            f"the map ({w:.1f} x {h:.1f} m from {grid.origin[0]:.2f}, {grid.origin[1]:.2f})",
            source=config.world,
            field="--map",
            hint="give the map of the place the data was recorded in, or its start in this map",
        )
    localiser = make_localiser(config, grid, localiser_rng(config.seed))
    localiser.reset(start, cov)
    carried = CarriedEstimate(localiser)
    rows = []
    counts: list[int] = []
    newest = pairs[0][1][-1]
    wall0 = time.perf_counter()
    for scan, arrived in pairs:
        for pose in arrived[:-1]:
            localiser.update_odometry(pose)
        newest = arrived[-1] if arrived else newest
        estimate, c = carried.step(newest, scan, first=not rows)
        rows.append((scan.stamp_s, scan, newest, estimate, c))
        counts.append(particle_count(localiser))
    wall_s = time.perf_counter() - wall0
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_s = np.array([r[0] for r in rows])
    est = np.array([r[3] for r in rows]).reshape(-1, 3)
    covs = np.array([r[4] for r in rows]).reshape(-1, 3, 3)
    made = dict(t_s=t_s, pose_est=est, cov=covs, folder=out, start=start, start_from=start_from)
    made |= dict(wall_s=wall_s, duration_s=data.duration_s, lidar=config.lidar, grid=grid)
    made["scan_angles_rad"] = pairs[0][0].angles_rad
    if rel is not None:
        made["relations"] = relations_metric(rel, t_s, est, relations).as_dict()
        (out / "relations.json").write_text(json.dumps(made["relations"], indent=2) + "\n")
    truth = _truth_at(data, t_s)
    _write_throughput(out, len(rows), wall_s, data.duration_s, start, start_from)
    odom = np.array([r[2] for r in rows]).reshape(-1, 3)
    agreement = scan_agreement([r[1] for r in rows], est, odom, grid, config)
    made["agreement"] = agreement
    unknown = np.full((len(rows), 3), np.nan)
    steps = [
        LoopStep(t - t_s[0], frozen_array(p), o, s, e, cv, False)
        for (t, s, o, e, cv), p in zip(rows, unknown if truth is None else truth, strict=True)
    ]
    log = monitor_log(steps, config, grid, localiser)
    if truth is None:
        from testbed.experiments.metrics import write_tum

        write_spec(config, out / "config.yaml")
        write_tum(out / "estimate.tum", t_s, est)
        scans = [r[1] for r in rows]
        write_agreement(out, agreement, grid, est, None, log, scans, config.lidar)
        return Replay(None, **made, monitor=log)
    coral = [math.nan] * len(steps)
    world = grid.to_world(Path(config.world).stem)
    result = evaluate_steps(steps, counts, coral, "replayed", wall_s, world, grid, log=log)
    save_results(result, config, out)
    return Replay(result, **made, monitor=log)


def monitor_log(
    steps: list[LoopStep], config: ExperimentConfig, grid: OccupancyGrid, localiser: Localiser
) -> MonitorLog:
    """The introspection monitor (``config.monitor``: its combiner, threshold and period,
    here in scans) along a replay: its risk, flag and components, the alignability at the
    estimate among them, every ``monitor.period_steps`` scans."""
    monitor = build_monitor(config, grid, localiser)
    log = MonitorLog()
    for i, step in enumerate(steps):
        log.record(i, step, monitor, config.monitor.period_steps, None)
    return log


def _write_throughput(
    out: Path, scans: int, wall_s: float, duration_s: float, start: NDArray, start_from: str
) -> None:
    """``replay.json``: scans, wall time, throughput, real-time factor and the start."""
    record = {
        "scans": scans,
        "wall_s": wall_s,
        "scans_per_s": scans / wall_s if wall_s > 0 else None,
        "duration_s": duration_s,
        "real_time_factor": duration_s / wall_s if wall_s > 0 else None,
        "start": [float(v) for v in start],
        "start_from": start_from,
    }
    (out / "replay.json").write_text(json.dumps(record, indent=2) + "\n")


def _start(
    data: Recorded,
    config: ExperimentConfig,
    grid: OccupancyGrid,
    initial_pose: ArrayLike | None,
    find_start: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64], str]:
    """The start pose, its covariance and where it came from."""
    if initial_pose is not None:
        return np.asarray(initial_pose, dtype=float).reshape(3), config.init_cov, "given"
    if data.start is not None:
        cov = config.init_cov if data.start_cov is None else data.start_cov
        return data.start, cov, "data"
    if data.truth is not None:
        return data.truth[0], config.init_cov, "truth"
    if find_start:
        return global_start(data, config, grid), config.init_cov, "global"
    raise InputError(
        "the data has no initial pose nor ground truth to start the localiser from",
        source=data.source,
        hint="give --initial-pose x,y,yaw or --global",
    )


def _truth_at(data: Recorded, t_s: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Ground truth at the scan stamps (nearest pose within the tolerance), or ``None``
    when the data has none or it does not cover every scan."""
    if data.truth is None or data.truth_t_s is None:
        return None
    truth, ok = nearest_poses(data.truth_t_s, data.truth, t_s)
    return truth if ok.all() else None


def nearest_poses(
    stamps: NDArray[np.float64], poses: NDArray[np.float64], t_s: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``(T, 3)`` the pose nearest each stamp (``stamps`` ascending), and whether it is
    within :data:`TRUTH_TOLERANCE_S`."""
    if len(stamps) > 1:
        idx = np.clip(np.searchsorted(stamps, t_s), 1, len(stamps) - 1)
        nearest = np.where(np.abs(stamps[idx - 1] - t_s) <= np.abs(stamps[idx] - t_s), idx - 1, idx)
    else:
        nearest = np.zeros(len(t_s), dtype=np.int64)
    return poses[nearest], np.abs(stamps[nearest] - t_s) <= TRUTH_TOLERANCE_S
