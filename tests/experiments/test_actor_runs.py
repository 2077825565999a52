"""A closed-loop run among people: deterministic, scored, written with the tracks."""

import dataclasses
import json
from pathlib import Path

import numpy as np
from helpers import box_world

from testbed.control.pure_pursuit import PursuitConfig
from testbed.experiments.results import save_results
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig, load_spec
from testbed.sim.actor_config import ActorsSpec
from worlds.lidar import LidarSpec

WAYS = (((1.0, 3.3), (9.0, 3.3)), ((9.0, 4.8), (1.0, 4.8)))


def _config(seed=0, people=3):
    return ExperimentConfig(
        world="box_world",
        seed=seed,
        lidar=LidarSpec(beams=90, backend="grid"),
        control=PursuitConfig(max_time_s=5.0),
        actors=ActorsSpec(people=people, paths=WAYS),
    )


def test_same_seed_same_run_among_people(tmp_path):
    world = box_world()
    a = run_experiment(_config(), world=world)
    b = run_experiment(_config(), world=world)
    assert np.array_equal(a.actors.people_xy, b.actors.people_xy)
    assert np.array_equal(a.pose_est, b.pose_est)
    assert a.actors.people_xy.shape == (len(a.t_s), 3, 2)
    s = a.summary()
    assert s.person_collisions is not None and s.min_person_distance_m is not None
    assert s.min_person_distance_m >= -1e-9  # discs never overlap the robot
    save_results(a, _config(), tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["person_collisions"] == s.person_collisions
    with np.load(tmp_path / "run.npz") as npz:
        np.testing.assert_array_equal(npz["actors_people_xy"], a.actors.people_xy)
    assert (tmp_path / "run.png").stat().st_size > 0


def test_without_actors_the_summary_has_no_social_fields():
    result = run_experiment(_config(people=0), world=box_world())
    s = result.summary()
    assert result.actors is None
    assert s.person_collisions is None and s.min_person_distance_m is None
    assert s.time_not_moving_s >= 0.0


def test_the_robot_crosses_a_ucy_replay_with_its_social_metrics(shared_data):
    example = Path(__file__).parents[2] / "docs" / "examples" / "ucy-zara01"
    spec = load_spec(ExperimentConfig, example / "spec.yaml")
    replay = dataclasses.replace(
        spec.actors.replay[0], file=str(shared_data / "people" / "ucy-crowds_zara01.txt")
    )
    config = dataclasses.replace(
        spec,
        world=str(example / "world.yaml"),
        lidar=LidarSpec(beams=90, backend="grid"),
        actors=dataclasses.replace(spec.actors, replay=(replay,)),
    )
    a, b = run_experiment(config), run_experiment(config)
    assert np.array_equal(a.pose_est, b.pose_est)
    assert np.array_equal(a.actors.people_xy, b.actors.people_xy, equal_nan=True)
    s = a.summary()
    assert s.outcome == "reached" and s.person_steps_in_obstacles == 0
    # It crossed the street the people walk along: some came within the social zone.
    assert s.min_person_distance_m is not None and s.min_person_distance_m < 3.6
    assert s.social_time_s > 0.0
    seen = np.isfinite(a.actors.people_xy[..., 0]).any(axis=0)
    assert 5 <= seen.sum() < a.actors.people_xy.shape[1]  # people came and went
