"""The closed-loop experiment: it reaches the goal accurately, repeats bit for bit, saves."""

from __future__ import annotations

import csv
import dataclasses
import json
import re

import numpy as np
import pytest
import yaml
from browser import check_page
from helpers import box_world, ell_world, room_walls

from testbed.experiments.metrics import ape, read_tum, statistics
from testbed.experiments.records import RunResult
from testbed.experiments.results import RESULT_FILES, save_results
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.config import MCLConfig
from worlds import LidarSpec
from worlds.config import from_mapping, to_plain
from worlds.errors import InputError
from worlds.se2 import Pose2
from worlds.world import World

# A filter that tracks well on a 10 m room keeps the position error to a few cm (about
# 3 cm rmse measured); 0.15 m fails when the estimate lags a filter update or diverges.
APE_RMSE_BOUND_M = 0.15


@pytest.fixture(scope="module")
def world_file(tmp_path_factory):
    return ell_world().save(tmp_path_factory.mktemp("world") / "ell.yaml")


@pytest.fixture(scope="module")
def config(world_file):
    return ExperimentConfig(
        world=str(world_file),
        seed=3,
        lidar=LidarSpec(beams=90, max_range_m=12.0, range_noise_std_m=0.02),
        mcl=MCLConfig(min_particles=200, max_particles=300),
    )


@pytest.fixture(scope="module")
def result(config):
    return run_experiment(config)


def test_short_run_reaches_the_goal_accurately(result):
    s = result.summary()
    assert s.outcome == "reached" and s.reached and s.collisions == 0
    assert s.ape_rmse_m < APE_RMSE_BOUND_M
    assert 10.0 < s.distance_m < 12.0  # 8 m east, then ~3 m south
    assert np.all(result.n_particles >= 200) and np.all(result.n_particles <= 300)
    goal = np.array([9.0, 1.0])
    assert np.hypot(*(result.pose_true[-1, :2] - goal)) < 0.4


def test_result_arrays_are_consistent(result):
    t = len(result.t_s)
    assert result.pose_true.shape == result.pose_est.shape == (t, 3)
    assert result.cov.shape == (t, 3, 3)
    np.testing.assert_allclose(result.t_s, np.arange(t) * 0.1)
    assert result.duration_s == pytest.approx(result.t_s[-1])
    assert result.summary().ape_rmse_m == pytest.approx(float(np.sqrt(np.mean(result.error_m**2))))


def test_same_seed_gives_bit_identical_runs(config, result):
    again = run_experiment(config)
    for name in RunResult.ARRAYS:
        a, b = getattr(result, name), getattr(again, name)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name
    other = run_experiment(dataclasses.replace(config, seed=4))
    assert not np.array_equal(result.pose_est, other.pose_est)


def test_the_run_page_renders_its_figures_with_time_and_error_on_hover(config, result, tmp_path):
    out = save_results(result, config, tmp_path / "run")
    check = check_page(out / "index.html", "track", tmp_path / "run.png")
    assert check.errors == []
    assert check.empty_figures == []
    assert "t 0.0 s" in check.hover_text and "error" in check.hover_text
    # Strict JSON in the figures: null, not NaN (which JSON.parse and plotly refuse).
    assert not re.search(r"[\[,:]\s*(NaN|Infinity)\b", (out / "index.html").read_text())


def test_progress_reports_simulated_time(config):
    seen = []
    run_experiment(config, progress=lambda t, limit: seen.append((t, limit)))
    assert seen and all(limit == config.control.max_time_s for _, limit in seen)
    assert [t for t, _ in seen] == sorted(t for t, _ in seen)


def test_save_results_writes_every_file(config, result, tmp_path):
    out = save_results(result, config, tmp_path / "run")
    for name in RESULT_FILES:
        assert (out / name).stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text(), parse_constant=_refuse)
    for key in (
        "ape_rmse_m",
        "ape_mean_m",
        "ape_max_m",
        "ape_heading_rmse_rad",
        "rpe_rmse_m_per_m",
        "distance_m",
        "duration_s",
        "real_time_factor",
        "reached",
        "collisions",
        "outcome",
    ):
        assert key in summary, key
    with (out / "steps.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(result.t_s)
    assert float(rows[-1]["error_m"]) == result.error_m[-1]
    t_gt, gt = read_tum(out / "groundtruth.tum")
    t_est, est = read_tum(out / "estimate.tum")
    np.testing.assert_array_equal(t_gt, result.t_s)
    np.testing.assert_array_equal(t_est, result.t_s)
    rmse = statistics(ape(gt, est).translation_m).rmse
    assert rmse == pytest.approx(summary["ape_rmse_m"], rel=1e-12, abs=1e-12)
    with np.load(out / "run.npz") as npz:
        np.testing.assert_array_equal(npz["pose_est"], result.pose_est)


def _refuse(token: str) -> None:
    raise ValueError(f"non-standard JSON constant {token}")


def test_config_round_trips_through_a_dict(config):
    assert from_mapping(ExperimentConfig, to_plain(config)) == config
    assert ExperimentConfig().lidar.range_noise_std_m == 0.02
    np.testing.assert_allclose(np.diag(ExperimentConfig().init_cov), [0.01, 0.01, 0.0025])


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"colour": "red"}, "colour"),
        ({"mcl": {"max_particles": 0}}, "max_particles"),
        ({"lidar": {"beam": 3}}, "lidar.beam"),
        ({"dt_s": 0}, "dt_s"),
        ({"odometry": {"alpha1": -0.1}}, "alpha1"),
        ({"lidar": {"range_noise_std_m": -0.02}}, "range_noise_std_m"),
    ],
)
def test_bad_config_fails_with_the_field(values, field):
    with pytest.raises(InputError, match=field):
        from_mapping(ExperimentConfig, values)


def test_a_path_is_driven_instead_of_a_route(config):
    path = ((1.0, 4.0), (5.0, 4.0), (5.5, 3.0))
    cfg = dataclasses.replace(config, path_xy=path)
    assert from_mapping(ExperimentConfig, to_plain(cfg)) == cfg
    r = run_experiment(cfg)
    assert r.outcome == "reached"
    np.testing.assert_allclose(r.pose_true[0], [1.0, 4.0, 0.0])  # facing the second point
    assert np.hypot(*(r.pose_true[-1, :2] - path[-1])) < 0.5
    with pytest.raises(InputError, match="not both"):
        dataclasses.replace(cfg, route="ell")
    with pytest.raises(InputError, match="two"):
        dataclasses.replace(config, path_xy=((1.0, 4.0),))


def test_unknown_route_fails_early(config):
    with pytest.raises(InputError, match="unknown route 'nope'"):
        run_experiment(dataclasses.replace(config, route="nope"))


def test_route_through_an_obstacle_fails_early(tmp_path):
    # start (1, 4) -> (3, 1): the straight segment cuts the shelf at (3, 2), 2 m x 0.6 m.
    w = box_world()
    w = dataclasses.replace(
        w,
        waypoints={**w.waypoints, "below": Pose2(3.0, 1.0, 0.0)},
        routes={"through": ("start", "below")},
    )
    path = w.save(tmp_path / "through.yaml")
    with pytest.raises(InputError, match="start -> below") as info:
        run_experiment(ExperimentConfig(world=str(path)))
    assert info.value.field == "route" and "around" in str(info.value)


def test_start_outside_the_map_fails_with_the_file(tmp_path):
    doc = box_world().to_dict()
    doc["waypoints"]["start"] = [-3.0, 4.0, 0.0]
    path = tmp_path / "outside.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match="outside") as info:
        run_experiment(ExperimentConfig(world=str(path)))
    assert str(path) in str(info.value)


def test_dead_reckon_keeps_the_estimate_along_a_featureless_corridor(tmp_path, monkeypatch):
    # A 30 m corridor and a 4 m lidar: inside it no scan fixes the position along it, and
    # MCL's odometry noise (nav2's alphas) lets the estimate drift along the corridor.
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # the monitor's alignability layers
    world = World(
        name="corridor",
        bounds=(0.0, 0.0, 30.0, 2.4),
        obstacles=room_walls(30.0, 2.4),
        waypoints={"start": Pose2(1.5, 1.2, 0.0)},
    )
    spec = {
        "world": str(world.save(tmp_path / "corridor.yaml")),
        "seed": 0,
        "path_xy": [[1.5, 1.2], [28.5, 1.2]],
        "lidar": {"beams": 180, "max_range_m": 4.0},
        "mcl": {"min_particles": 200, "max_particles": 300},
        "monitor": {"enabled": True, "train_poses": 40},
    }
    runs = {
        policy: run_experiment(
            from_mapping(ExperimentConfig, {**spec, "mitigation": {"policy": policy}})
        )
        for policy in ("none", "dead_reckon")
    }
    kept = runs["dead_reckon"]
    assert kept.outcome == "reached"
    assert np.count_nonzero(kept.mitigation == "dead_reckon") >= 1
    assert kept.error_m.max() < 0.6 < 0.5 * runs["none"].error_m.max()
