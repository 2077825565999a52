"""ROS 2 bags out and in: record a closed-loop run as a rosbag2, replay any localiser on one.

:func:`record_run` drives one run (as ``testbed drive``) and writes, into one folder, the
usual results (:mod:`testbed.experiments.results`), the robot's map as ``map.yaml`` +
``map.pgm`` (``map_server``'s format) and the run as a rosbag2 in ``bag/`` (sqlite3 or
MCAP storage, written with the pure-Python ``rosbags`` library, no ROS needed):

==================  ===================================================  ==================
topic (default)     type                                                 frames
==================  ===================================================  ==================
``/scan``           ``sensor_msgs/msg/LaserScan``                        ``base_link``
``/odom``           ``nav_msgs/msg/Odometry``                            ``odom`` -> ``base_link``
``/tf``             ``tf2_msgs/msg/TFMessage`` (odom -> base_link)       ``odom`` -> ``base_link``
``/ground_truth``   ``geometry_msgs/msg/PoseStamped`` (map -> base_link) ``map``
``/initialpose``    ``geometry_msgs/msg/PoseWithCovarianceStamped``      ``map``
``/estimate``       ``geometry_msgs/msg/PoseWithCovarianceStamped``      ``map``
==================  ===================================================  ==================

One message of each per control step, stamped with the simulated time (ns from 0); the
lidar sits at the robot's centre, so scans are in ``base_link``. ``/initialpose`` (once,
as RViz's "2D Pose Estimate" gives nav2 AMCL its start) holds the start and its
covariance; ``/estimate`` the live localiser's estimate.

:func:`replay_bag` runs any localiser offline on such a bag, or on a user's recording with
the same message types (topic names in :class:`BagTopics`): every odometry message is fed
to the localiser, then every scan stamped at or after it, in stamp order; ground truth
(``PoseStamped`` or ``Odometry``, nearest stamp) gives APE and the usual results folder.

The live run of :func:`record_run` hands its localiser the scans and poses as the bag
stores them (ranges as float32, angles from float32 ``angle_min`` / ``angle_increment``,
yaw through a quaternion; :class:`~testbed.io.bag_messages.AsStored`), so
replaying the bag with the same localiser and seed repeats the live run's localiser
exactly.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from testbed.experiments.records import RunResult
from testbed.experiments.results import save_results
from testbed.experiments.runner import evaluate_steps, localiser_rng, run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.io.bag_messages import (
    ODOM_TYPE,
    POSE_COV_TYPE,
    POSE_TYPE,
    SCAN_TYPE,
    TF_TYPE,
    AsStored,
    Messages,
    cov_from_msg,
    pose_from_msg,
    scan_from_msg,
    stamp_ns,
    stamp_s,
    typestore,
)
from testbed.localisation.protocol import CarriedEstimate, Localiser, particle_count
from testbed.localisation.registry import make_localiser
from testbed.loop import LoopStep
from worlds.config import stage
from worlds.errors import InputError
from worlds.grid import load_map
from worlds.lidar import Scan
from worlds.records import frozen_array

# Where record_run puts the bag and the map inside its folder.
BAG_DIR = "bag"
MAP_FILE = "map.yaml"
# A truth pose further than this from a scan's stamp does not score it (s).
TRUTH_TOLERANCE_S = 0.05
# rosbag2 metadata version written (Humble reads 8 and below).
BAG_VERSION = 8


@stage("bag")
class BagTopics:
    """Topic names of a bag, and its storage.

    Args:
        scan: ``sensor_msgs/LaserScan``.
        odom: ``nav_msgs/Odometry``.
        tf: ``tf2_msgs/TFMessage`` (written; replay reads odometry from ``odom``).
        ground_truth: ``geometry_msgs/PoseStamped`` or ``nav_msgs/Odometry`` in the map
            frame; optional on replay (no APE without it).
        initial_pose: ``geometry_msgs/PoseWithCovarianceStamped``; optional on replay.
        estimate: ``geometry_msgs/PoseWithCovarianceStamped`` (written).
        storage: ``sqlite3`` or ``mcap`` (written; replay reads either).
    """

    scan: str = "/scan"
    odom: str = "/odom"
    tf: str = "/tf"
    ground_truth: str = "/ground_truth"
    initial_pose: str = "/initialpose"
    estimate: str = "/estimate"
    storage: Literal["sqlite3", "mcap"] = "sqlite3"


# ------------------------------------------------------------------------- record


@dataclass(frozen=True)
class Recording:
    """What :func:`record_run` wrote."""

    folder: Path
    bag: Path
    map_yaml: Path
    result: RunResult
    messages: int


def record_run(
    config: ExperimentConfig,
    out_dir: str | Path,
    topics: BagTopics | None = None,
    progress: Callable[[float, float], None] | None = None,
) -> Recording:
    """Drive one run and write its results folder, its map and its rosbag2.

    Args:
        config: The experiment.
        out_dir: The folder (created; its ``bag/`` must not exist yet).
        topics: Topic names and storage.
        progress: ``progress(t_s, time_limit_s)`` after every control step.

    Raises:
        InputError: A bad spec, or ``out_dir/bag`` already exists.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    topics = BagTopics() if topics is None else topics
    out = Path(out_dir)
    bag = out / BAG_DIR
    if bag.exists():
        raise InputError(
            f"{bag} already exists", field="--out", hint="pick a new folder or remove it"
        )
    msgs = Messages()
    steps: list[LoopStep] = []
    wrapped: list[AsStored] = []

    def wrap(localiser: Localiser) -> Localiser:
        wrapped.append(AsStored(localiser, config.lidar.max_range_m))
        return wrapped[0]

    result = run_experiment(config, progress, on_step=steps.append, wrap_localiser=wrap)
    out.mkdir(parents=True, exist_ok=True)
    save_results(result, config, out)
    map_yaml = result.grid.save(out / MAP_FILE)
    plugin = StoragePlugin.MCAP if topics.storage == "mcap" else StoragePlugin.SQLITE3
    ts = msgs.ts
    count = 0
    with Writer(bag, version=BAG_VERSION, storage_plugin=plugin) as writer:
        conns = {
            name: writer.add_connection(getattr(topics, name), msgtype, typestore=ts)
            for name, msgtype in (
                ("initial_pose", POSE_COV_TYPE),
                ("odom", ODOM_TYPE),
                ("tf", TF_TYPE),
                ("scan", SCAN_TYPE),
                ("ground_truth", POSE_TYPE),
                ("estimate", POSE_COV_TYPE),
            )
        }

        def put(name: str, msg: Any, stamp: int) -> None:
            nonlocal count
            writer.write(conns[name], stamp, ts.serialize_cdr(msg, msg.__msgtype__))
            count += 1

        start, start_cov = wrapped[0].reset_to
        put("initial_pose", msgs.pose_cov_stamped(start, start_cov, 0), 0)
        for step in steps:
            t = stamp_ns(step.t_s)
            put("odom", msgs.odometry(step.odom_pose, t), t)
            put("tf", msgs.tf(step.odom_pose, t), t)
            put("scan", msgs.scan(step.scan, t, config.lidar.max_range_m, config.dt_s), t)
            put("ground_truth", msgs.pose_stamped(step.pose_true, t), t)
            put("estimate", msgs.pose_cov_stamped(step.estimate, step.cov, t), t)
    return Recording(out, bag, map_yaml, result, count)


# ------------------------------------------------------------------------- replay


@dataclass(frozen=True)
class Replay:
    """A localiser replayed on a bag.

    Args:
        result: The run (``None`` without ground truth).
        t_s: ``(T,)`` scan stamps (s).
        pose_est: ``(T, 3)`` estimates at the scans, map frame.
        cov: ``(T, 3, 3)`` covariances.
        folder: The results folder written.
    """

    result: RunResult | None
    t_s: NDArray[np.float64]
    pose_est: NDArray[np.float64]
    cov: NDArray[np.float64]
    folder: Path


def _read(bag: Path, topics: BagTopics) -> dict[str, list[Any]]:
    """The bag's messages on the replay topics, deserialised, in stamp order."""
    from rosbags.highlevel import AnyReader

    if not bag.exists():
        raise InputError(f"no bag at {bag}", field="BAG")
    wanted = {
        topics.scan: "scan",
        topics.odom: "odom",
        topics.ground_truth: "ground_truth",
        topics.initial_pose: "initial_pose",
    }
    out: dict[str, list[Any]] = {name: [] for name in wanted.values()}
    try:
        with AnyReader([bag], default_typestore=typestore()) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            for topic, kind, msgtype in (
                (topics.scan, "scan", (SCAN_TYPE,)),
                (topics.odom, "odom", (ODOM_TYPE,)),
            ):
                if topic not in types:
                    raise InputError(
                        f"the bag has no {kind} topic {topic!r} (topics: "
                        f"{', '.join(sorted(types)) or 'none'})",
                        source=bag,
                        hint=f"name it with --{kind}-topic",
                    )
                if types[topic] not in msgtype:
                    raise InputError(
                        f"topic {topic!r} is {types[topic]}, not {msgtype[0]}", source=bag
                    )
            conns = [c for c in reader.connections if c.topic in wanted]
            for conn, _t, raw in reader.messages(connections=conns):
                out[wanted[conn.topic]].append(reader.deserialize(raw, conn.msgtype))
    except InputError:
        raise
    except Exception as exc:  # a corrupt or foreign file is the user's input
        raise InputError(f"cannot read the bag: {type(exc).__name__}: {exc}", source=bag) from None
    if not out["scan"] or not out["odom"]:
        empty = topics.scan if not out["scan"] else topics.odom
        raise InputError(f"the bag has no messages on {empty!r}", source=bag)
    return out


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` is a rosbag2: a folder with ``metadata.yaml``, or an ``.mcap`` /
    ``.db3`` file."""
    p = Path(path)
    return (p.is_dir() and (p / "metadata.yaml").exists()) or p.suffix in (".mcap", ".db3")


def bag_scans(bag: str | Path, topics: BagTopics | None = None) -> tuple[Scan, ...]:
    """A bag's scans with their ground-truth poses as ``pose_world`` (nearest stamp), for
    tools that need aligned scans (CorAl's evaluation); scans without a truth pose within
    :data:`TRUTH_TOLERANCE_S` are left out.

    Raises:
        InputError: No bag, no scan or odometry topic, or no ground truth on ``topics``.
    """
    topics = BagTopics() if topics is None else topics
    data = _read(Path(bag), topics)
    if not data["ground_truth"]:
        raise InputError(
            f"the bag has no ground truth on {topics.ground_truth!r}: its scans have no "
            "aligned poses",
            source=bag,
        )
    scans = [scan_from_msg(m) for m in sorted(data["scan"], key=stamp_s)]
    t_s = np.array([s.stamp_s for s in scans])
    truth, ok = _nearest_truth(data["ground_truth"], t_s)
    return tuple(
        replace(s, pose_world=p) for s, p, keep in zip(scans, truth, ok, strict=True) if keep
    )


def _truth_pose(msg: Any) -> NDArray[np.float64]:
    """``PoseStamped`` or ``Odometry`` as a map-frame pose."""
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    return pose_from_msg(pose)


def replay_bag(
    bag: str | Path,
    config: ExperimentConfig,
    out_dir: str | Path,
    map_yaml: str | Path | None = None,
    topics: BagTopics | None = None,
    initial_pose: ArrayLike | None = None,
) -> Replay:
    """Run the spec's localiser on a bag's odometry and scans; write a results folder.

    Args:
        bag: The rosbag2 folder (or file).
        config: Its ``localiser`` (with the built-ins' sections), ``seed`` (the localiser's
            random stream, as a live run's) and ``init_std`` (when the bag has no initial
            pose message) are used.
        out_dir: Results folder (the usual files with ground truth; else ``config.yaml``,
            ``estimate.tum`` and ``steps.csv``).
        map_yaml: The map; default ``map.yaml`` beside the bag folder (where
            :func:`record_run` puts it).
        topics: Topic names.
        initial_pose: ``(3,)`` start pose, overriding the bag's initial pose message and
            its first ground truth.

    Raises:
        InputError: No bag, no map, missing scan or odometry topic, no start pose.
    """
    from testbed.experiments.metrics import write_tum
    from testbed.experiments.results import write_spec

    topics = BagTopics() if topics is None else topics
    bag = Path(bag)
    map_path = Path(map_yaml) if map_yaml is not None else bag.parent / MAP_FILE
    if not map_path.exists():
        raise InputError(f"no map at {map_path}", field="--map", hint="give the map YAML")
    grid = load_map(map_path)
    data = _read(bag, topics)
    config = replace(config, world=str(map_path))
    start, cov = _start(data, config, initial_pose, bag)
    localiser = make_localiser(config, grid, localiser_rng(config.seed))
    localiser.reset(start, cov)
    carried = CarriedEstimate(localiser)
    odom = sorted(data["odom"], key=stamp_s)
    scans = sorted(data["scan"], key=stamp_s)
    rows: list[tuple[float, Scan, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]
    rows = []
    counts: list[int] = []
    k = 0
    newest: NDArray[np.float64] | None = None
    wall0 = time.perf_counter()
    for msg in scans:
        t = stamp_s(msg)
        # Every odometry message up to the scan: all but the newest here, the newest with
        # the scan.
        arrived = []
        while k < len(odom) and stamp_s(odom[k]) <= t:
            arrived.append(pose_from_msg(odom[k].pose.pose))
            k += 1
        for pose in arrived[:-1]:
            localiser.update_odometry(pose)
        newest = arrived[-1] if arrived else newest
        if newest is None:
            continue  # no odometry yet
        scan = scan_from_msg(msg)
        estimate, c = carried.step(newest, scan, first=not rows)
        rows.append((t, scan, newest, estimate, c))
        counts.append(particle_count(localiser))
    wall_s = time.perf_counter() - wall0
    if not rows:
        raise InputError(
            f"no scan on {topics.scan!r} comes at or after an odometry message on {topics.odom!r}",
            source=bag,
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_s = np.array([r[0] for r in rows])
    est = np.array([r[3] for r in rows]).reshape(-1, 3)
    covs = np.array([r[4] for r in rows]).reshape(-1, 3, 3)
    truth = _truth_at(data["ground_truth"], t_s)
    if truth is None:
        write_spec(config, out / "config.yaml")
        write_tum(out / "estimate.tum", t_s, est)
        return Replay(None, t_s, est, covs, out)
    steps = [
        LoopStep(t - t_s[0], frozen_array(p), o, s, e, cv, False)
        for (t, s, o, e, cv), p in zip(rows, truth, strict=True)
    ]
    coral = [math.nan] * len(steps)
    world = grid.to_world(map_path.stem)
    result = evaluate_steps(steps, counts, coral, "replayed", wall_s, world, grid)
    save_results(result, config, out)
    return Replay(result, t_s, est, covs, out)


def _start(
    data: dict[str, list[Any]],
    config: ExperimentConfig,
    initial_pose: ArrayLike | None,
    bag: Path,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The start pose and covariance: the option, the bag's initial pose, its first truth."""
    if initial_pose is not None:
        return np.asarray(initial_pose, dtype=float).reshape(3), config.init_cov
    if data["initial_pose"]:
        msg = data["initial_pose"][0]
        return pose_from_msg(msg.pose.pose), cov_from_msg(msg.pose.covariance)
    if data["ground_truth"]:
        first = min(data["ground_truth"], key=stamp_s)
        return _truth_pose(first), config.init_cov
    raise InputError(
        "the bag has no initial pose nor ground truth to start the localiser from",
        source=bag,
        hint="give --initial-pose x,y,yaw",
    )


def _truth_at(msgs: list[Any], t_s: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Ground truth at the scan stamps (nearest message within the tolerance), or ``None``
    when the bag has none or it does not cover every scan."""
    if not msgs:
        return None
    truth, ok = _nearest_truth(msgs, t_s)
    return truth if ok.all() else None


def _nearest_truth(
    msgs: list[Any], t_s: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """``(T, 3)`` the truth pose nearest each stamp, and whether it is within the tolerance."""
    msgs = sorted(msgs, key=stamp_s)
    stamps = np.array([stamp_s(m) for m in msgs])
    poses = np.array([_truth_pose(m) for m in msgs])
    idx = np.clip(np.searchsorted(stamps, t_s), 1, len(stamps) - 1) if len(stamps) > 1 else None
    if idx is None:
        nearest = np.zeros(len(t_s), dtype=np.int64)
    else:
        nearest = np.where(np.abs(stamps[idx - 1] - t_s) <= np.abs(stamps[idx] - t_s), idx - 1, idx)
    return poses[nearest], np.abs(stamps[nearest] - t_s) <= TRUTH_TOLERANCE_S
