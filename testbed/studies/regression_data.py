"""Regression scenarios on recorded robot data: a bag or a laser log replayed in a map.

A bounds file's scenario (:mod:`testbed.studies.regression`) with a ``replay`` section
replays recorded data instead of driving the simulator; its ``config`` gives the
localiser's sections and the seed, as for any scenario::

    aces-raw:
      config: {seed: 0}
      replay:
        data: ../../../shared/data/laser/raw/aces.clf.bz2
        map: ../../../shared/data/laser/aces-corrected.log.gz
        relations: ../../../shared/data/laser/raw/aces.relations

Paths are relative to the bounds file. ``map`` is a map YAML, or a CARMEN corrected log
whose map is built (``testbed map-build``'s defaults) once per log and kept in the cache
beside the alignability layers'. Without ``initial_pose`` the start is found by global
localisation, which the run's seed drives like the localiser.

What a replay records: with ``relations``, the SLAM benchmark's mean translational and
rotational relation errors (:data:`RELATION_METRICS`); without, the APE against the data's
ground truth (:data:`APE_METRICS`), which the data must then hold. A replay fails when it
loses the map (:mod:`testbed.io.agreement`) or its largest error (the APE max, or a
relation's translational error) exceeds the bounds file's ``failure_m``.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from testbed.experiments.alignability_layers import cache_root
from testbed.experiments.spec import ExperimentConfig
from testbed.io.carmen import is_log
from worlds.errors import InputError

# The metrics of a simulated run or of a replay with ground truth (m) ...
APE_METRICS = ("ape_rmse_m", "ape_max_m")
# ... and of a replay scored by the benchmark's relations: mean errors (m, deg).
RELATION_METRICS = ("relations_trans_m", "relations_rot_deg")
# Version of the built-map cache's files.
MAP_CACHE_VERSION = 1


class ReplaySource(BaseModel):
    """A scenario's ``replay`` section (paths relative to the bounds file).

    Args:
        data: A rosbag2 folder, ROS 1 bag or CARMEN log.
        map: A map YAML, or a CARMEN corrected log to build the map from.
        relations: The data's ``.relations`` file; its metric is what the scenario records.
        initial_pose: ``[x, y, yaw]`` start in the map; ``None``: the data's, else found
            by global localisation.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    data: str
    map: str
    relations: str | None = None
    initial_pose: list[float] | None = Field(None, min_length=3, max_length=3)


@dataclass(frozen=True)
class ReplayJob:
    """A replay source with its paths resolved (each checked to exist).

    Args:
        data, map, relations: Absolute paths (``relations`` may be ``None``).
        initial_pose: ``(3,)`` start, or ``None``.
    """

    data: Path
    map: Path
    relations: Path | None
    initial_pose: tuple[float, float, float] | None

    @property
    def metrics(self) -> tuple[str, ...]:
        """The metrics a replay of this source records."""
        return RELATION_METRICS if self.relations is not None else APE_METRICS


def resolve_source(source: ReplaySource, bounds_path: Path, field: str) -> ReplayJob:
    """The source's paths against the bounds file's folder.

    Raises:
        InputError: A path that does not exist (named by its field).
    """
    base = bounds_path.resolve().parent
    paths = {}
    for name in ("data", "map", "relations"):
        value = getattr(source, name)
        if value is None:
            paths[name] = None
            continue
        path = (base / value).resolve()
        if not path.exists():
            raise InputError(
                f"no such file: {path}",
                source=bounds_path,
                field=f"{field}.{name}",
                hint="paths are relative to the bounds file",
            )
        paths[name] = path
    pose = None if source.initial_pose is None else tuple(source.initial_pose)
    return ReplayJob(paths["data"], paths["map"], paths["relations"], pose)  # type: ignore[arg-type]


def map_yaml(job: ReplayJob, cache_dir: str | Path | None = None) -> Path:
    """The map YAML of a job: its ``map`` if it is one, else the map built from that CARMEN
    log with ``testbed map-build``'s defaults, cached by the log's bytes (default folder:
    ``maps`` under :func:`~testbed.experiments.alignability_layers.cache_root`)."""
    if not is_log(job.map):
        return job.map
    from quality.maps.build import MapBuildConfig
    from testbed.studies.log_maps import MapBuildRun, log_maps

    run = MapBuildRun(build=MapBuildConfig())
    key = hashlib.sha256(job.map.read_bytes())
    key.update(f"map-v{MAP_CACHE_VERSION}{run.build!r}".encode())
    folder = Path(cache_dir) if cache_dir is not None else cache_root() / "maps"
    path = folder / f"{job.map.name.split('.')[0]}-{key.hexdigest()[:16]}.yaml"
    if not path.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        log_maps(job.map, run=run)[0].clean.save(path)
    return path


def run_replay(config: ExperimentConfig, job: ReplayJob) -> tuple[dict[str, float], str]:
    """One seed of a replay scenario: what it measured (:attr:`ReplayJob.metrics`, and
    the largest error a failure is judged by) and its outcome (``tracked`` or
    ``lost_map``)."""
    from testbed.io.any_data import replay_data

    with tempfile.TemporaryDirectory(prefix="regress-replay-") as out:
        done = replay_data(
            job.data, config, out, map_yaml(job), job.initial_pose, relations=job.relations
        )
    outcome = "tracked" if done.agreement is None else done.agreement.outcome
    if job.relations is None:
        if done.result is None:
            raise InputError(
                "the data has no ground truth to score the replay by",
                source=job.data,
                field="replay.relations",
                hint="give the data's relations file, or data with a ground-truth topic",
            )
        summary = done.result.summary()
        return {m: float(getattr(summary, m)) for m in APE_METRICS}, outcome
    rel = done.relations or {}
    measured = {
        "relations_trans_m": rel["trans_m"][0],
        "relations_rot_deg": rel["rot_deg"][0],
        "relations_trans_max_m": rel["trans_max_m"],
    }
    return measured, outcome
