"""The localiser registry: built-in names, import strings to a user's class, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from helpers import DeadReckoning, ell_world
from typer.testing import CliRunner

from testbed.cli.main import app
from testbed.experiments.runner import localiser_rng, run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.config import MCLConfig
from testbed.localisation.protocol import Localiser, missing_methods, particle_count
from testbed.localisation.registry import (
    MclLocaliser,
    localiser_names,
    make_localiser,
    register_localiser,
)
from worlds import LidarSpec, OccupancyGrid
from worlds.config import from_mapping
from worlds.errors import InputError

USER_CLASS = "helpers:DeadReckoning"

runner = CliRunner()


@pytest.fixture(scope="module")
def world_file(tmp_path_factory):
    return ell_world().save(tmp_path_factory.mktemp("world") / "ell.yaml")


@pytest.fixture(scope="module")
def config(world_file):
    return ExperimentConfig(
        world=str(world_file),
        seed=3,
        lidar=LidarSpec(beams=90, max_range_m=12.0),
        mcl=MCLConfig(min_particles=200, max_particles=300),
    )


def _with(config, **localiser):
    return from_mapping(ExperimentConfig, {"localiser": localiser}, config)


def test_the_default_is_mcl_behind_the_protocol(config):
    grid = OccupancyGrid.from_world(ell_world(), 0.1)
    loc = make_localiser(config, grid, localiser_rng(0))
    assert isinstance(loc, MclLocaliser) and isinstance(loc, Localiser)
    loc.reset([1.0, 1.0, 0.0], np.diag([0.01, 0.01, 0.001]))
    assert particle_count(loc) == 300
    assert localiser_names()[:2] == ("mcl", "icp_ekf")


def test_a_user_class_runs_through_its_import_string_with_its_options(config):
    result = run_experiment(_with(config, name=USER_CLASS, options={"cov_scale": 4.0}))
    assert result.outcome == "reached"
    # The options reached the class: its covariance is the initial one times 4.
    np.testing.assert_allclose(result.cov[-1], 4.0 * config.init_cov)
    assert np.all(result.n_particles == 0)  # no particles
    # Odometry alone drifts (0.7 m over this 10 m route); MCL, which reads the scans, less.
    assert 0.0 < result.summary().ape_max_m < 1.5
    assert run_experiment(config).summary().ape_rmse_m < result.summary().ape_rmse_m


def test_a_class_in_a_file_runs_through_its_path(config, tmp_path):
    src = tmp_path / "my_loc.py"
    src.write_text("from helpers import DeadReckoning as FileLocaliser\n")
    user = run_experiment(_with(config, name=f"{src}:FileLocaliser"))
    again = run_experiment(_with(config, name=USER_CLASS))
    np.testing.assert_array_equal(user.pose_est, again.pose_est)


def test_a_registered_name_is_usable_in_the_spec(config):
    register_localiser("dead_reckoning", lambda grid, cfg, rng: DeadReckoning(grid, None, rng=rng))
    result = run_experiment(_with(config, name="dead_reckoning"))
    reference = run_experiment(_with(config, name=USER_CLASS))
    np.testing.assert_array_equal(result.pose_est, reference.pose_est)
    with pytest.raises(InputError, match="cannot register"):
        register_localiser("mcl", lambda grid, cfg, rng: None)


@pytest.mark.parametrize(
    ("localiser", "field", "words"),
    [
        ({"name": "nope"}, "localiser.name", "unknown localiser 'nope'"),
        ({"name": "helpers:NotALocaliser"}, "localiser.name", "no update_odometry, update_scan"),
        ({"name": "helpers:Missing"}, "localiser.name", "has no class 'Missing'"),
        ({"name": "no_such_module:X"}, "localiser.name", "cannot import 'no_such_module'"),
        ({"name": "/no/such/file.py:X"}, "localiser.name", "cannot import"),
        ({"name": "mcl", "options": {"a": 1}}, "localiser.options", "takes no options"),
    ],
)
def test_bad_localiser_names_the_field(localiser, field, words):
    with pytest.raises(InputError, match=field) as info:
        from_mapping(ExperimentConfig, {"localiser": localiser})
    assert words in str(info.value)


def test_options_the_class_does_not_take_name_the_options(config):
    spec = _with(config, name=USER_CLASS, options={"nope": 1})
    with pytest.raises(InputError, match=r"localiser\.options"):
        run_experiment(spec)


def test_missing_methods_lists_what_a_class_lacks():
    assert missing_methods(DeadReckoning) == []
    assert missing_methods(MclLocaliser) == []
    assert missing_methods(object) == ["reset", "update_odometry", "update_scan", "estimate"]


def test_cli_drive_runs_a_user_class(world_file, tmp_path):
    out = tmp_path / "run"
    args = ["drive", "--world", str(world_file), "--localiser", USER_CLASS, "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["localiser"] == {"name": USER_CLASS, "options": {}}


@pytest.mark.parametrize("name", ["nope", "helpers:NotALocaliser"])
def test_cli_drive_refuses_a_bad_localiser_in_one_line(world_file, name):
    result = runner.invoke(app, ["drive", "--world", str(world_file), "--localiser", name])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "localiser.name" in lines[0], result.output


@pytest.mark.parametrize("name", ["icp_ekf", USER_CLASS])
def test_the_gym_env_runs_any_localiser(name):
    from helpers import box_world

    from testbed.gym.env import NavigationEnv

    env = NavigationEnv(box_world(), localisation="localiser", localiser={"name": name})
    try:
        env.reset(seed=0, options={"start": (1.0, 4.0, 0.0), "goal": (3.0, 4.0)})
        for _ in range(10):
            *_, info = env.step(np.array([1.0, 0.0]))
        assert info["n_particles"] == 0 and info["localisation_error_m"] < 0.3
    finally:
        env.close()


def test_the_gym_env_refuses_mcl_with_another_localiser_named():
    from helpers import box_world

    from testbed.gym.env import NavigationEnv

    with pytest.raises(InputError, match=r"env\.localisation"):
        NavigationEnv(box_world(), localisation="mcl", localiser={"name": "icp_ekf"})
