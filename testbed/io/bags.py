"""ROS 2 bags out and in: record a closed-loop run as a rosbag2, replay any localiser on one.

:func:`record_run` drives one run (as ``testbed drive``) and writes, into one folder, the
usual results (:mod:`testbed.experiments.results`), the robot's map as ``map.yaml`` +
``map.pgm`` (``map_server``'s format) and the run as a rosbag2 in ``bag/`` (sqlite3 or
MCAP storage, written with the pure-Python ``rosbags`` library, no ROS needed):

==================  ===================================================  ==================
topic (default)     type                                                 frames
==================  ===================================================  ==================
``/scan``           ``sensor_msgs/msg/LaserScan``                        ``base_link`` or ``laser``
``/odom``           ``nav_msgs/msg/Odometry``                            ``odom`` -> ``base_link``
``/tf``             ``tf2_msgs/msg/TFMessage`` (odom -> base_link)       ``odom`` -> ``base_link``
``/tf_static``      ``tf2_msgs/msg/TFMessage`` (once; a mounted lidar)   ``base_link`` -> ``laser``
``/ground_truth``   ``geometry_msgs/msg/PoseStamped`` (map -> base_link) ``map``
``/initialpose``    ``geometry_msgs/msg/PoseWithCovarianceStamped``      ``map``
``/estimate``       ``geometry_msgs/msg/PoseWithCovarianceStamped``      ``map``
==================  ===================================================  ==================

One message of each per control step, stamped with the simulated time (ns from 0). A lidar
at the robot's centre scans in ``base_link``; a mounted one (``lidar.mount``) in ``laser``,
whose pose on the robot is on ``/tf_static``. ``/initialpose`` (once,
as RViz's "2D Pose Estimate" gives nav2 AMCL its start) holds the start and its
covariance; ``/estimate`` the live localiser's estimate.

:func:`replay_bag` runs any localiser offline (:func:`testbed.io.replay.replay`) on such a
bag, a ROS 1 bag, or a user's recording with the same message types (topic and frame names
in :class:`BagTopics`); ground truth (``PoseStamped`` or ``Odometry``, nearest stamp) gives
APE and the usual results folder. The lidar's pose on the robot comes from ``/tf_static``
and ``/tf`` (the chain from ``base_frame`` to the scans' ``frame_id``), else from the spec's
``lidar.mount``. A bag that :func:`record_run` wrote replays with the ``config.yaml``
beside it (:func:`recording_config`): same seed, same localiser, same estimate.

The live run of :func:`record_run` hands its localiser the scans and poses as the bag
stores them (ranges as float32, angles from float32 ``angle_min`` / ``angle_increment``,
yaw through a quaternion; :class:`~testbed.io.bag_messages.AsStored`), so
replaying the bag with the same localiser and seed repeats the live run's localiser
exactly (the mount too, as ``/tf_static`` stores it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from testbed.experiments.records import RunResult
from testbed.experiments.results import save_results
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.io.bag_messages import (
    LASER_FRAME,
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
    transform_from_msg,
    typestore,
)
from testbed.io.frames import frame_id, frame_pose, tf_edges
from testbed.io.replay import Recorded, Replay, nearest_poses, replay, with_mount
from testbed.localisation.protocol import Localiser
from testbed.loop import LoopStep
from worlds.config import stage
from worlds.errors import InputError
from worlds.grid import load_map
from worlds.lidar import Scan

# Where record_run puts the bag, the map and the spec inside its folder.
BAG_DIR = "bag"
MAP_FILE = "map.yaml"
CONFIG_FILE = "config.yaml"
# rosbag2 metadata version written (Humble reads 8 and below).
BAG_VERSION = 8


@stage("bag")
class BagTopics:
    """Topic and frame names of a bag, and its storage.

    Args:
        scan: ``sensor_msgs/LaserScan``.
        odom: ``nav_msgs/Odometry`` (else the odometry comes from ``tf``).
        tf: ``tf2_msgs/TFMessage`` (written; replay reads the lidar's mount from it).
        tf_static: ``tf2_msgs/TFMessage``, the lidar's mount (written for a mounted lidar;
            replay reads it).
        ground_truth: ``geometry_msgs/PoseStamped`` or ``nav_msgs/Odometry`` in the map
            frame; optional on replay (no APE without it).
        initial_pose: ``geometry_msgs/PoseWithCovarianceStamped``; optional on replay.
        estimate: ``geometry_msgs/PoseWithCovarianceStamped`` (written).
        base_frame: The robot's base frame (``base_link``, ``base_footprint``): the lidar's
            mount is the tf chain from it to the scans' ``frame_id``.
        odom_frame: The odometry frame: without messages on ``odom``, replay reads the
            odometry from the ``odom_frame -> base_frame`` transforms on ``tf``.
        storage: ``sqlite3`` or ``mcap`` (written; replay reads either).
    """

    scan: str = "/scan"
    odom: str = "/odom"
    tf: str = "/tf"
    tf_static: str = "/tf_static"
    ground_truth: str = "/ground_truth"
    initial_pose: str = "/initialpose"
    estimate: str = "/estimate"
    base_frame: str = "base_link"
    odom_frame: str = "odom"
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


def stored_mount(config: ExperimentConfig) -> ExperimentConfig:
    """The spec with its lidar's mount as ``/tf_static`` gives it back (yaw through a
    quaternion), so that a live run and its replay use the same mount to the last bit."""
    if not config.lidar.mounted:
        return config
    msg = Messages().tf_static(config.lidar.mount)
    mount = frame_pose(tf_edges([msg]), msg.transforms[0].header.frame_id, LASER_FRAME)
    assert mount is not None  # one edge, written just above
    lidar = replace(config.lidar, mount=tuple(float(v) for v in mount))
    return replace(config, lidar=lidar)


def record_run(
    config: ExperimentConfig,
    out_dir: str | Path,
    topics: BagTopics | None = None,
    progress: Callable[[float, float], None] | None = None,
) -> Recording:
    """Drive one run and write its results folder, its map and its rosbag2.

    Args:
        config: The experiment (a mounted lidar's mount is used as ``/tf_static`` stores
            it, :func:`stored_mount`; ``config.yaml`` holds that).
        out_dir: The folder (created; its ``bag/`` must not exist yet).
        topics: Topic names and storage.
        progress: ``progress(t_s, time_limit_s)`` after every control step.

    Raises:
        InputError: A bad spec, or ``out_dir/bag`` already exists.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    topics = BagTopics() if topics is None else topics
    config = stored_mount(config)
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
    scan_frame = LASER_FRAME if config.lidar.mounted else topics.base_frame
    written = [
        ("initial_pose", POSE_COV_TYPE),
        ("odom", ODOM_TYPE),
        ("tf", TF_TYPE),
        ("scan", SCAN_TYPE),
        ("ground_truth", POSE_TYPE),
        ("estimate", POSE_COV_TYPE),
    ]
    if config.lidar.mounted:
        written.append(("tf_static", TF_TYPE))
    with Writer(bag, version=BAG_VERSION, storage_plugin=plugin) as writer:
        conns = {
            name: writer.add_connection(getattr(topics, name), msgtype, typestore=ts)
            for name, msgtype in written
        }

        def put(name: str, msg: Any, stamp: int) -> None:
            nonlocal count
            writer.write(conns[name], stamp, ts.serialize_cdr(msg, msg.__msgtype__))
            count += 1

        if config.lidar.mounted:
            put("tf_static", msgs.tf_static(config.lidar.mount, topics.base_frame), 0)
        start, start_cov = wrapped[0].reset_to
        put("initial_pose", msgs.pose_cov_stamped(start, start_cov, 0), 0)
        for step in steps:
            t = stamp_ns(step.t_s)
            scan = msgs.scan(step.scan, t, config.lidar.max_range_m, config.dt_s, scan_frame)
            put("odom", msgs.odometry(step.odom_pose, t), t)
            put("tf", msgs.tf(step.odom_pose, t), t)
            put("scan", scan, t)
            put("ground_truth", msgs.pose_stamped(step.pose_true, t), t)
            put("estimate", msgs.pose_cov_stamped(step.estimate, step.cov, t), t)
    return Recording(out, bag, map_yaml, result, count)


# ------------------------------------------------------------------------- replay


def recording_config(bag: str | Path) -> Path | None:
    """The ``config.yaml`` that :func:`record_run` wrote beside a bag, or ``None``."""
    path = Path(bag).parent / CONFIG_FILE
    return path if (Path(bag).parent / BAG_DIR) == Path(bag) and path.is_file() else None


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
        topics.tf: "tf",
        topics.tf_static: "tf_static",
    }
    # (tf and tf_static on one topic: its messages go to one of them; replay reads both)
    out: dict[str, list[Any]] = {name: [] for name in (*wanted.values(), "tf", "tf_static")}
    try:
        with AnyReader([bag], default_typestore=typestore()) as reader:
            types = {c.topic: c.msgtype for c in reader.connections}
            for topic, kind, msgtype in (
                (topics.scan, "scan", (SCAN_TYPE,)),
                (topics.odom, "odom", (ODOM_TYPE,)),
            ):
                if topic not in types and not (kind == "odom" and topics.tf in types):
                    raise InputError(
                        f"the bag has no {kind} topic {topic!r} (topics: "
                        f"{', '.join(sorted(types)) or 'none'})",
                        source=bag,
                        hint=f"name it with --{kind}-topic",
                    )
                if topic in types and types[topic] not in msgtype:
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
    if not out["scan"]:
        raise InputError(f"the bag has no messages on {topics.scan!r}", source=bag)
    return out


def _odometry(
    data: dict[str, list[Any]], topics: BagTopics, bag: Path
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(K,)`` stamps and ``(K, 3)`` poses of the odometry, in stamp order: the odometry
    topic's messages, else the ``odom_frame -> base_frame`` transforms on ``/tf``.

    Raises:
        InputError: Neither.
    """
    if data["odom"]:
        odom = sorted(data["odom"], key=stamp_s)
        poses = np.array([pose_from_msg(m.pose.pose) for m in odom]).reshape(-1, 3)
        return np.array([stamp_s(m) for m in odom]), poses
    pair = (frame_id(topics.odom_frame), frame_id(topics.base_frame))
    edges = [
        t
        for msg in data["tf"]
        for t in msg.transforms
        if (frame_id(t.header.frame_id), frame_id(t.child_frame_id)) == pair
    ]
    if not edges:
        raise InputError(
            f"the bag has no odometry: no messages on {topics.odom!r} and no {pair[0]} -> "
            f"{pair[1]} transform on {topics.tf!r}",
            source=bag,
            hint="name them with --odom-topic, --odom-frame or --base-frame",
        )
    edges.sort(key=stamp_s)
    poses = np.array([transform_from_msg(t.transform) for t in edges])
    return np.array([stamp_s(t) for t in edges]), poses


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` is a bag: a rosbag2 folder with ``metadata.yaml``, an ``.mcap`` /
    ``.db3`` file, or a ROS 1 ``.bag``."""
    p = Path(path)
    return (p.is_dir() and (p / "metadata.yaml").exists()) or p.suffix in (".mcap", ".db3", ".bag")


def bag_scans(bag: str | Path, topics: BagTopics | None = None) -> tuple[Scan, ...]:
    """A bag's scans with their ground-truth poses as ``pose_world`` (nearest stamp), for
    tools that need aligned scans (CorAl's evaluation); scans without a truth pose within
    :data:`~testbed.io.replay.TRUTH_TOLERANCE_S` are left out.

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
    truth_t, truth = _stamped_truth(data["ground_truth"])
    poses, ok = nearest_poses(truth_t, truth, t_s)
    return tuple(
        replace(s, pose_world=p) for s, p, keep in zip(scans, poses, ok, strict=True) if keep
    )


def _truth_pose(msg: Any) -> NDArray[np.float64]:
    """``PoseStamped`` or ``Odometry`` as a map-frame pose."""
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    return pose_from_msg(pose)


def _stamped_truth(msgs: list[Any]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(G,)`` stamps and ``(G, 3)`` poses of truth messages, in stamp order."""
    msgs = sorted(msgs, key=stamp_s)
    return np.array([stamp_s(m) for m in msgs]), np.array([_truth_pose(m) for m in msgs])


def _mount(
    data: dict[str, list[Any]], topics: BagTopics, mount_known: bool, bag: Path
) -> NDArray[np.float64] | None:
    """``(3,)`` the lidar's pose in the base frame from the bag's tf, or ``None`` (the scans
    are in the base frame, or the caller knows the mount).

    Raises:
        InputError: The scans' frame has no transform to the base frame and the caller
            knows no mount.
    """
    scan_frame = frame_id(data["scan"][0].header.frame_id)
    base = frame_id(topics.base_frame)
    mount = frame_pose(tf_edges(data["tf_static"] + data["tf"]), base, scan_frame)
    if mount is not None and scan_frame != base:
        return mount
    if scan_frame in (base, "") or mount_known:
        return None
    raise InputError(
        f"the scans' frame {scan_frame!r} has no transform to the base frame {base!r} on "
        f"{topics.tf_static} or {topics.tf}",
        source=bag,
        hint="name the base frame with --base-frame, or give the lidar's pose with --mount x,y,yaw",
    )


def read_bag(
    bag: str | Path, topics: BagTopics | None = None, mount_known: bool = False
) -> Recorded:
    """A bag's odometry, scans, ground truth, initial pose and the lidar's mount.

    Args:
        bag: The rosbag2 folder (or file) or ROS 1 ``.bag``.
        topics: Topic and frame names.
        mount_known: The caller has the lidar's mount (the spec's, or given): a scan
            frame without tf to the base frame is then no error.

    Raises:
        InputError: No bag, a missing scan or odometry topic, or a scan frame with no
            transform to the base frame (:func:`_mount`).
    """
    topics = BagTopics() if topics is None else topics
    bag = Path(bag)
    data = _read(bag, topics)
    odom_t_s, odom = _odometry(data, topics, bag)
    scans = tuple(scan_from_msg(m) for m in sorted(data["scan"], key=stamp_s))
    truth_t, truth = _stamped_truth(data["ground_truth"]) if data["ground_truth"] else (None, None)
    start = start_cov = None
    if data["initial_pose"]:
        msg = data["initial_pose"][0]
        start, start_cov = pose_from_msg(msg.pose.pose), cov_from_msg(msg.pose.covariance)
    return Recorded(
        source=bag,
        scans=scans,
        odom_t_s=odom_t_s,
        odom=odom,
        truth_t_s=truth_t,
        truth=truth,
        start=start,
        start_cov=start_cov,
        mount=_mount(data, topics, mount_known, bag),
        duration_s=scans[-1].stamp_s - scans[0].stamp_s,
    )


def replay_bag(
    bag: str | Path,
    config: ExperimentConfig,
    out_dir: str | Path,
    map_yaml: str | Path | None = None,
    topics: BagTopics | None = None,
    initial_pose: ArrayLike | None = None,
    mount: ArrayLike | None = None,
    find_start: bool = False,
    relations: str | Path | None = None,
) -> Replay:
    """Run the spec's localiser on a bag's odometry and scans; write a results folder.

    Args:
        bag: The rosbag2 folder (or file) or ROS 1 ``.bag``.
        config: Its ``localiser`` (with the built-ins' sections), ``seed`` (the localiser's
            random stream, as a live run's), ``lidar`` and ``init_std`` (when the bag has
            no initial pose message) are used; a recording's own is
            :func:`recording_config`.
        out_dir: Results folder (the usual files with ground truth; else ``config.yaml``,
            ``estimate.tum`` and ``replay.json``).
        map_yaml: The map; default ``map.yaml`` beside the bag folder (where
            :func:`record_run` puts it).
        topics: Topic and frame names.
        initial_pose: ``(3,)`` start pose, overriding the bag's initial pose message and
            its first ground truth.
        mount: ``(3,)`` the lidar's pose in the base frame, overriding the bag's tf.
        find_start: Without a start pose in the bag, find one by global localisation.
        relations: A ``.relations`` file for the bag's stamps (their metric).

    Raises:
        InputError: No bag, no map, missing scan or odometry topic, a scan frame with no
            transform to the base frame, no start pose.
    """
    bag = Path(bag)
    map_path = Path(map_yaml) if map_yaml is not None else bag.parent / MAP_FILE
    if not map_path.exists():
        raise InputError(f"no map at {map_path}", field="--map", hint="give the map YAML")
    grid = load_map(map_path)
    data = read_bag(bag, topics, mount_known=mount is not None or config.lidar.mounted)
    config = with_mount(replace(config, world=str(map_path)), data, mount)
    return replay(data, config, grid, out_dir, initial_pose, find_start, relations)
