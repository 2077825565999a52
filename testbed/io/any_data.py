"""Replay whatever robot data a path names: a CARMEN log or a bag (rosbag2 or ROS 1)."""

from __future__ import annotations

from pathlib import Path

from numpy.typing import ArrayLike

from testbed.experiments.spec import ExperimentConfig
from testbed.io.bags import BagTopics, replay_bag
from testbed.io.carmen import is_log, replay_log
from testbed.io.replay import Replay
from worlds.errors import InputError


def replay_data(
    data: str | Path,
    config: ExperimentConfig,
    out_dir: str | Path,
    map_yaml: str | Path | None,
    initial_pose: ArrayLike | None = None,
    find_start: bool = True,
    relations: str | Path | None = None,
    mount: ArrayLike | None = None,
    topics: BagTopics | None = None,
) -> Replay:
    """:func:`~testbed.io.carmen.replay_log` for a log, else
    :func:`~testbed.io.bags.replay_bag` with ``topics`` (default: its default topics; a
    bag's map may be ``None``: its ``map.yaml``).

    Raises:
        InputError: A log without a map, and what the readers and the replay refuse.
    """
    how = dict(initial_pose=initial_pose, mount=mount, find_start=find_start, relations=relations)
    if is_log(data):
        if map_yaml is None:
            raise InputError("a log needs a map", field="--map", hint="give --map MAP.yaml")
        return replay_log(data, config, out_dir, map_yaml, **how)
    return replay_bag(data, config, out_dir, map_yaml, topics, **how)
