"""The experiment spec: one typed tree, YAML in and out, errors naming the file and field."""

from __future__ import annotations

import dataclasses

import pytest
import yaml
from typer.testing import CliRunner

from testbed.cli.main import app
from testbed.experiments.spec import ExperimentConfig, experiment_part, load_spec
from testbed.gym.config import NavEnvConfig
from testbed.studies.alignability import StudyConfig
from testbed.studies.compare import CompareConfig
from worlds import LidarSpec, RobotSpec
from worlds.config import expand_dotted, from_mapping, merge, to_plain
from worlds.errors import InputError

SPECS = (ExperimentConfig, CompareConfig, StudyConfig, NavEnvConfig)


@pytest.mark.parametrize("cls", SPECS)
def test_every_spec_round_trips_through_yaml(cls, tmp_path):
    config = from_mapping(cls, {"dt_s": 0.2, "lidar": {"beams": 90}, "mcl.max_particles": 900})
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(to_plain(config), sort_keys=False))
    again = load_spec(cls, path)
    assert again == config and again.lidar.beams == 90 and again.mcl.max_particles == 900


def test_specs_are_frozen_and_hashable():
    config = ExperimentConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.seed = 3  # type: ignore[misc]
    assert hash(config) == hash(ExperimentConfig())


def test_a_nested_section_merges_key_by_key():
    base = ExperimentConfig(lidar=LidarSpec(beams=90, max_range_m=12.0))
    changed = from_mapping(ExperimentConfig, {"lidar": {"beams": 30}}, base)
    assert (changed.lidar.beams, changed.lidar.max_range_m) == (30, 12.0)
    assert expand_dotted({"a.b.c": 1, "a": {"d": 2}}) == {"a": {"b": {"c": 1}, "d": 2}}
    assert merge({"a": {"b": 1, "c": 2}}, {"a": {"c": 3}}) == {"a": {"b": 1, "c": 3}}


def test_one_robot_radius_for_the_simulator_the_route_check_and_the_planner():
    robot = RobotSpec(radius_m=0.3, planning_margin_m=0.1)
    config = CompareConfig(robot=robot)
    assert config.robot.planning_radius_m == pytest.approx(0.4)
    assert experiment_part(config, seed=0).robot == robot


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"lidar": {"beams": "sixty"}}, "lidar.beams"),
        ({"seed": "three"}, "seed"),
        ({"seed": True}, "seed"),
        ({"colour": "red"}, "colour"),
        ({"mcl": {"laser_max_dist": 2.0}}, "mcl.laser_max_dist"),
        ({"dt_s": -0.1}, "dt_s"),
        ({"lidar": {"max_range_m": ".nan"}}, "lidar.max_range_m"),
        ({"odometry": {"alpha1": ".nan"}}, "odometry.alpha1"),
        ({"control": {"lookahead_m": ".inf"}}, "control.lookahead_m"),
        ({"init_std": [0.1, 0.1]}, "init_std.2"),
        ({"robot": {"radius_m": 0}}, "robot.radius_m"),
        ({"mcl": {"resampler": "roulette"}}, "mcl.resampler"),
        ({"planner": {"weight": -1}}, "planner.weight"),
        ({"path_xy": [[0, 0]]}, "path_xy"),
    ],
)
def test_bad_experiment_yaml_is_one_line_naming_file_and_field_exit_2(doc, field, tmp_path):
    path = tmp_path / "exp.yaml"
    # YAML's own spelling of NaN and infinity, unquoted.
    path.write_text(yaml.safe_dump(doc).replace("'.nan'", ".nan").replace("'.inf'", ".inf"))
    with pytest.raises(InputError) as info:
        load_spec(ExperimentConfig, path)
    assert info.value.field == field and info.value.source == str(path)
    result = CliRunner().invoke(app, ["drive", "--config", str(path), "--out", str(tmp_path)])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and f"'{field}'" in lines[0], result.output
    assert "Traceback" not in result.output


def test_a_yaml_that_is_not_a_mapping_is_named(tmp_path):
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(InputError, match="mapping") as info:
        load_spec(ExperimentConfig, path)
    assert info.value.source == str(path)


@pytest.mark.parametrize(
    ("cls", "values", "field"),
    [
        (CompareConfig, {"seeds": 0}, "seeds"),
        (StudyConfig, {"metrics_from": "truth"}, "metrics_from"),
        (StudyConfig, {"seeds": [1, 1]}, "seeds"),
        (StudyConfig, {"path_xy": [[0, 0], [1, 0]]}, "path_xy"),
        (CompareConfig, {"seed": 2}, "seed"),
        (CompareConfig, {"planner": {"name": "dijkstra"}}, "planner.name"),
        (CompareConfig, {"route": "tour"}, "route"),
        (NavEnvConfig, {"localisation": "slam"}, "env.localisation"),
        (NavEnvConfig, {"mcl": {"max_particles": 0}}, "env.mcl.max_particles"),
    ],
)
def test_every_job_spec_names_its_field(cls, values, field):
    with pytest.raises(InputError) as info:
        from_mapping(cls, values)
    assert info.value.field == field
