"""Regression scenarios on recorded data: a bag replayed in its map records its APE, paths
resolve against the bounds file, a log's map is built once, bad sections name their field."""

from __future__ import annotations

import os

import numpy as np
import pytest
import yaml
from helpers import ell_world, square_room_log

from testbed.experiments.spec import ExperimentConfig
from testbed.io.bags import record_run
from testbed.localisation.config import MCLConfig
from testbed.studies.regression import load_bounds, run_regression, write_bounds
from testbed.studies.regression_data import APE_METRICS, ReplayJob, map_yaml
from worlds import LidarSpec
from worlds.errors import InputError


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    world = ell_world().save(tmp_path_factory.mktemp("world") / "ell.yaml")
    config = ExperimentConfig(
        world=str(world),
        seed=3,
        lidar=LidarSpec(beams=90, max_range_m=12.0),
        mcl=MCLConfig(min_particles=200, max_particles=300),
    )
    return record_run(config, tmp_path_factory.mktemp("rec") / "run")


def _bounds(folder, scenario):
    path = folder / "bounds.yaml"
    path.write_text(yaml.safe_dump({"seeds": 2, "scenarios": {"bag": scenario}}))
    return path


def test_a_replayed_bag_records_its_ape_and_the_section_survives_a_re_record(recording, tmp_path):
    folder = tmp_path / "suite"
    folder.mkdir()
    replay = {
        "data": os.path.relpath(recording.bag, folder),
        "map": os.path.relpath(recording.map_yaml, folder),
    }
    mcl = {"min_particles": 200, "max_particles": 300}
    bounds = load_bounds(_bounds(folder, {"config": {"seed": 5, "mcl": mcl}, "replay": replay}))
    (scenario,) = bounds.scenarios
    assert scenario.metrics == APE_METRICS and scenario.replay.data == recording.bag.resolve()
    (check,) = run_regression(bounds, localisers=["mcl"])
    assert [r.seed for r in check.runs] == [5, 6] and not check.recorded
    for run in check.runs:
        assert run.outcome == "tracked" and run.measured["ape_rmse_m"] < 0.1
    # Two seeds, two streams: the replays differ (the localiser's seed is the scenario's).
    assert check.runs[0].measured != check.runs[1].measured
    write_bounds(bounds, [check])
    again = load_bounds(bounds.path)
    assert again.scenarios[0].replay == scenario.replay
    record = again.scenarios[0].recorded["mcl"].stats
    for metric in APE_METRICS:
        median = check.measured.stats[metric]["median"]
        assert median <= record[metric]["median"] < median + 0.001


def test_replay_paths_resolve_against_the_bounds_file_and_a_missing_one_is_named(
    recording, tmp_path
):
    replay = {"data": "nowhere.bag", "map": str(recording.map_yaml)}
    with pytest.raises(InputError) as err:
        load_bounds(_bounds(tmp_path, {"config": {}, "replay": replay}))
    assert err.value.field == "scenarios.bag.replay.data"
    assert str(tmp_path / "nowhere.bag") in err.value.problem


def test_a_record_of_other_metrics_than_the_scenarios_is_refused(recording, tmp_path):
    replay = {
        "data": str(recording.bag),
        "map": str(recording.map_yaml),
        "relations": str(recording.map_yaml),  # any existing file: only the metrics matter
    }
    stats = {"median": 0.1, "p90": 0.1, "worst": 0.1}
    ape_record = {"ape_rmse_m": stats, "ape_max_m": stats, "failure_rate": 0.0}
    scenario = {"config": {}, "replay": replay, "recorded": {"mcl": ape_record}}
    with pytest.raises(InputError, match="not this scenario's metrics") as err:
        load_bounds(_bounds(tmp_path, scenario))
    assert err.value.field == "scenarios.bag.recorded.mcl"


def test_the_map_of_a_log_is_built_once_and_kept(tmp_path):
    log = square_room_log(tmp_path / "room.log")
    job = ReplayJob(log, log, None, None)
    cache = tmp_path / "cache"
    first = map_yaml(job, cache)
    built = first.stat().st_mtime_ns
    assert map_yaml(job, cache) == first and first.stat().st_mtime_ns == built
    # Another log (other bytes) gets its own map.
    other = square_room_log(tmp_path / "room2.log", side_m=5.0)
    assert map_yaml(ReplayJob(other, other, None, None), cache) != first
    # A map YAML is used as it is.
    assert map_yaml(ReplayJob(log, first, None, None), cache) == first
    assert np.all([p.suffix in (".yaml", ".pgm") for p in cache.iterdir()])
