"""The Gymnasium environment: API contract, determinism, vector envs, rewards, costs."""

from __future__ import annotations

import gc
import math
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from helpers import box_world

import testbed
from testbed.gym.config import NavEnvConfig
from testbed.gym.cost_layer import CostLayer
from testbed.gym.env import OBS_EXTRA, NavigationEnv, observation
from testbed.gym.spawn import sample_start_goal, world_assets
from worlds.errors import InputError

REPO = Path(__file__).resolve().parents[2]

# box_world: the line y = 4 is clear from wall to wall (inner faces at x = 0.2 and 9.8).
START = (1.0, 4.0, 0.0)
GOAL = (3.0, 4.0)


def small_env(**kwargs) -> NavigationEnv:
    return NavigationEnv(box_world(), **kwargs)


def rollout(env: gym.Env, seed: int, n: int, options=None):
    """Observations, rewards and infos of ``n`` seeded random steps (reset when done)."""
    env.action_space.seed(seed)
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, info)]
    for _ in range(n):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        out.append((obs, reward, info))
        if terminated or truncated:
            obs, info = env.reset()
            out.append((obs, 0.0, info))
    return out


# ------------------------------------------------------------------- registration


def test_import_registers_ids_without_pybullet():
    code = (
        "import sys, gymnasium, testbed\n"
        "assert 'pybullet' not in sys.modules and 'testbed.gym.env' not in sys.modules\n"
        "print(sorted(i for i in gymnasium.registry if i.startswith('testbed/')))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == str(sorted(testbed.ENV_IDS)).split()


@pytest.mark.parametrize("env_id", sorted(testbed.ENV_IDS))
def test_check_env_passes_on_every_registered_id(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in caught] == []
    assert env.spec.max_episode_steps == testbed.MAX_EPISODE_STEPS


def test_check_env_passes_with_mcl_and_a_cost_layer():
    grid = world_assets(box_world(), 0.05, 0.5).grid
    layer = np.linspace(0.0, 1.0, grid.shape[1])[None, :].repeat(grid.shape[0], axis=0)
    env = gym.make(
        "testbed/World-v0",
        world=box_world(),
        localisation="mcl",
        mcl={"min_particles": 100, "max_particles": 200},
        cost="layer",
        cost_layer=layer,
        render_mode="rgb_array",
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    assert [str(w.message) for w in caught] == []


def test_generic_id_defaults_to_the_warehouse():
    env = gym.make("testbed/World-v0")
    assert env.unwrapped.world.name == "warehouse"
    env.close()


# ------------------------------------------------------------------- determinism


@pytest.mark.parametrize("localisation", ["ground_truth", "mcl"])
def test_same_seed_same_episode_and_fresh_arrays(localisation):
    kwargs = {"localisation": localisation, "mcl": {"min_particles": 100, "max_particles": 200}}
    a, b = small_env(**kwargs), small_env(**kwargs)
    run_a, run_b = rollout(a, 7, 40), rollout(b, 7, 40)
    for (obs_a, r_a, info_a), (obs_b, r_b, info_b) in zip(run_a, run_b, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        assert r_a == r_b
        assert info_a["cost"] == info_b["cost"]
        np.testing.assert_array_equal(info_a["pose_estimate"], info_b["pose_estimate"])
    # Every observation and info array is its own object.
    arrays = [x for obs, _, info in run_a for x in (obs, info["pose_true"], info["pose_estimate"])]
    for i, x in enumerate(arrays):
        assert not any(np.shares_memory(x, y) for y in arrays[i + 1 :])
    other = rollout(small_env(**kwargs), 8, 0)
    assert not np.array_equal(run_a[0][2]["pose_true"], other[0][2]["pose_true"])
    a.close()
    b.close()


def test_random_starts_and_goals_are_clear_far_apart_and_seeded():
    assets = world_assets(box_world(), 0.05, 0.5)
    clearance = assets.grid.distance_field[
        tuple(assets.grid.world_to_cell(assets.spawn_xy).T[::-1])
    ]
    assert clearance.min() >= 0.5
    starts, goals = [], []
    for seed in range(50):
        start, goal = sample_start_goal(assets.spawn_xy, 3.0, np.random.default_rng(seed))
        assert math.hypot(*(start[:2] - goal)) >= 3.0
        starts.append(start)
        goals.append(goal)
    again = sample_start_goal(assets.spawn_xy, 3.0, np.random.default_rng(0))
    np.testing.assert_array_equal(again[0], starts[0])
    assert len({tuple(s[:2]) for s in starts}) > 40
    # A start given in the options keeps its pose; the goal is drawn far enough from it.
    env = small_env()
    for seed in range(10):
        _, info = env.reset(seed=seed, options={"start": START})
        np.testing.assert_array_equal(info["pose_true"], START)
        assert info["distance_to_goal_m"] >= env.config.min_goal_distance_m
    env.close()


def test_a_world_given_by_name_is_built_once_per_process():
    assert world_assets("corridor", 0.05, 0.5) is world_assets("corridor", 0.05, 0.5)


# ------------------------------------------------------------------- vector envs


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_runs_two_envs(mode):
    envs = gym.make_vec("testbed/Corridor-v0", num_envs=2, vectorization_mode=mode)
    obs, info = envs.reset(seed=3)
    assert obs.shape == (2, envs.single_observation_space.shape[0])
    assert not np.array_equal(obs[0], obs[1])  # the two sub-envs draw their own episodes
    for _ in range(5):
        obs, reward, _, _, info = envs.step(envs.action_space.sample())
    assert obs.shape[0] == reward.shape[0] == 2
    assert info["cost"].shape == (2,)
    envs.close()


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs Linux /proc")
def test_creating_and_closing_200_envs_does_not_leak():
    world = box_world()
    for _ in range(20):  # warm-up: allocator pools, numba dispatch, PyBullet's first client
        gym.make("testbed/World-v0", world=world).close()
    gc.collect()
    before = _rss_bytes()
    for k in range(200):
        env = gym.make("testbed/World-v0", world=world)
        env.reset(seed=k)
        env.step(env.action_space.sample())
        env.close()
    gc.collect()
    grown_mb = (_rss_bytes() - before) / 2**20
    assert grown_mb < 30.0, f"RSS grew by {grown_mb:.1f} MB over 200 envs"


# ------------------------------------------------------------------- bad input


def test_bad_options_fail_with_clear_errors():
    with pytest.raises(InputError, match="unknown world"):
        gym.make("testbed/World-v0", world="no_such_world")
    env = small_env()
    with pytest.raises(InputError, match=r"options\.goal"):
        env.reset(options={"goal": (3.0, 2.0)})  # inside the shelf at (3, 2)
    with pytest.raises(InputError, match=r"options\.start"):
        env.reset(options={"start": (0.1, 4.0, 0.0)})  # inside the west wall
    with pytest.raises(InputError, match=r"options\.goal"):
        env.reset(options={"goal": (30.0, 4.0)})  # outside the bounds
    with pytest.raises(InputError, match="unknown waypoint"):
        env.reset(options={"goal": "nowhere"})
    with pytest.raises(InputError, match=r"options\.colour"):
        env.reset(options={"colour": "red"})
    env.close()
    with pytest.raises(InputError, match=r"env\.speed"):
        small_env(speed=2.0)
    with pytest.raises(InputError, match=r"env\.localisation"):
        small_env(localisation="gps")
    with pytest.raises(InputError, match=r"env\.cost"):
        small_env(cost="layer")  # no layer given
    with pytest.raises(InputError, match=r"mcl\.max_particles"):
        small_env(mcl={"max_particles": 0})
    with pytest.raises(InputError, match="cost_layer"):
        small_env(cost_layer=np.zeros((3, 3)))  # not the grid's shape
    with pytest.raises(InputError, match="cost_layer"):
        CostLayer(np.full((4, 4), 1.5), 0.5)
    with pytest.raises(InputError, match="render_mode"):
        small_env(render_mode="human")
    cramped = small_env(spawn_clearance_m=5.0)  # no cell of the room is 5 m from a wall
    with pytest.raises(InputError, match=r"env\.spawn_clearance_m"):
        cramped.reset(seed=0)
    _, info = cramped.reset(seed=0, options={"start": START, "goal": GOAL})  # given: fine
    assert info["distance_to_goal_m"] == pytest.approx(2.0)
    cramped.close()


def test_a_cost_function_out_of_range_fails_at_the_step():
    env = small_env(cost="layer", cost_layer=lambda xy: np.full(len(xy), 2.0))
    with pytest.raises(InputError, match="cost_layer"):
        env.reset(seed=0)
    env.close()


# ------------------------------------------------------------------ the task itself


def test_observation_known_answer_in_the_box_world():
    env = small_env(lidar={"beams": 4, "range_noise_std_m": 0.0})  # beams at -pi, -pi/2, 0, pi/2
    obs, info = env.reset(seed=0, options={"start": (1.0, 4.0, math.pi / 2), "goal": (9.0, 4.0)})
    diagonal = math.hypot(10.0, 8.0)
    # Facing north: behind (south) 3.8 m to the wall, right (east) 8.8 m, ahead (north)
    # 3.8 m, left (west) 0.8 m.
    max_range = env.config.lidar.max_range_m
    np.testing.assert_allclose(obs[:4], np.array([3.8, 8.8, 3.8, 0.8]) / max_range, atol=1e-6)
    np.testing.assert_allclose(
        obs[4:7], [8.0 / diagonal, 0.0, -1.0], atol=1e-6
    )  # goal to the right
    np.testing.assert_array_equal(obs[7:], [0.0, 0.0])  # ground truth: no uncertainty
    assert obs.shape == (4 + OBS_EXTRA,) and obs.dtype == np.float32
    # A section given as a mapping replaces only the parameters it names.
    assert env.config.lidar == replace(NavEnvConfig().lidar, beams=4, range_noise_std_m=0.0)
    assert info["localisation_error_m"] == 0.0 and info["cost"] == 0.0
    env.close()


def test_observation_uncertainty_is_the_worst_direction_std():
    cov = np.diag([0.5**2, 0.1**2, 0.2**2])
    obs = observation(np.full(3, np.inf), 10.0, np.zeros(3), cov, np.array([1.0, 0.0]), 10.0)
    np.testing.assert_allclose(obs, [1, 1, 1, 0.1, 1, 0, 0.5 / 2.0, 0.2 / math.pi], atol=1e-6)


@pytest.mark.numerics
def test_observation_ranges_are_numpys_fmin_and_division_rounded_once():
    # Bit for bit on purpose: fmin, one float64 division and one cast to float32 are
    # correctly rounded on every CPU, and that single rounding to float32 (not a division
    # in float32, which rounds twice) is what this checks; a 1-ulp bound would let a
    # double rounding through.
    rng = np.random.default_rng(3)
    ranges = rng.uniform(0.0, 15.0, 500)
    ranges[::7], ranges[1::11], ranges[2::13] = np.inf, np.nan, 12.0
    obs = observation(ranges, 12.0, np.zeros(3), np.zeros((3, 3)), np.array([1.0, 0.0]), 10.0)
    want = (np.fmin(ranges, 12.0) / 12.0).astype(np.float32)
    assert obs[:500].tobytes() == want.tobytes()
    # float32 ranges are read as float64, as the simulator's are.
    as_32 = observation(
        ranges.astype(np.float32), 12.0, np.zeros(3), np.zeros((3, 3)), np.array([1.0, 0.0]), 10.0
    )
    want_32 = (np.fmin(ranges.astype(np.float32).astype(float), 12.0) / 12.0).astype(np.float32)
    assert as_32[:500].tobytes() == want_32.tobytes()


@pytest.mark.parametrize(
    ("action", "expected"),
    [
        (np.array([0.5, -2.0], np.float32), (0.5, -1.0)),
        (np.array([3.0, 0.25]), (1.0, 0.25)),
        ([-4, 1], (-1.0, 1.0)),
        ((0.0, -0.5), (0.0, -0.5)),
    ],
)
def test_actions_are_clipped_and_non_finite_ones_rejected(action, expected):
    env = small_env()
    env.reset(seed=0, options={"start": START, "goal": GOAL})
    obs_env = small_env()
    obs_env.reset(seed=0, options={"start": START, "goal": GOAL})
    np.testing.assert_array_equal(env.step(action)[0], obs_env.step(np.array(expected))[0])
    for bad in (np.array([np.nan, 0.0]), np.array([0.0, np.inf]), [1.0], [[0.1, 0.2, 0.3]]):
        with pytest.raises(InputError, match="action"):
            env.step(bad)
    env.close()
    obs_env.close()


def test_driving_to_the_goal_earns_progress_and_the_goal_reward():
    env = small_env()
    cfg = env.config
    _, info = env.reset(seed=0, options={"start": START, "goal": GOAL})
    d0, total, steps = info["distance_to_goal_m"], 0.0, 0
    terminated = False
    while not terminated:
        _, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
        total += reward
        steps += 1
        assert not truncated and steps < 50
    assert info["is_success"] and not info["collided"]
    assert info["distance_to_goal_m"] <= cfg.goal_radius_m
    progress = d0 - info["distance_to_goal_m"]
    expected = cfg.progress_reward * progress - steps * cfg.time_penalty + cfg.goal_reward
    assert total == pytest.approx(expected, abs=1e-9)
    assert steps == math.ceil((d0 - cfg.goal_radius_m) / (cfg.max_speed_mps * cfg.dt_s) - 1e-9)
    env.close()


def test_hitting_a_wall_terminates_with_the_collision_penalty():
    env = small_env()
    env.reset(seed=0, options={"start": (1.0, 4.0, math.pi), "goal": (9.0, 4.0)})
    for _ in range(20):
        _, reward, terminated, _, info = env.step(np.array([1.0, 0.0], np.float32))
        if terminated:
            break
    assert terminated and info["collided"] and not info["is_success"]
    assert reward <= -env.config.collision_penalty
    # The blocked robot stayed clear of the wall (inner face at x = 0.2).
    assert info["pose_true"][0] - env.config.robot.radius_m >= 0.2
    env.close()


def test_error_cost_indicates_localisation_error_above_the_threshold():
    env = small_env(localisation="mcl", mcl={"min_particles": 200, "max_particles": 300})
    costs, errors = [], []
    for obs, _, info in rollout(env, 0, 60, options={"start": START, "goal": (8.0, 4.0)}):
        costs.append(info["cost"])
        errors.append(info["localisation_error_m"])
        assert info["n_particles"] > 0
        assert obs[-2] > 0.0  # MCL reports an uncertainty
    assert costs == [float(e > env.config.error_threshold_m) for e in errors]
    assert max(errors) < 0.5  # MCL keeps track in the box world
    env.close()


def test_layer_cost_is_the_layer_at_the_true_position():
    def east_is_risky(xy):
        return (xy[:, 0] > 2.0).astype(float)

    env = small_env(cost="layer", cost_layer=east_is_risky)
    _, info = env.reset(seed=0, options={"start": START, "goal": (9.0, 4.0)})
    assert info["cost"] == info["layer_cost"] == 0.0
    for _ in range(15):  # 1.5 m east, past x = 2
        _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
    assert info["pose_true"][0] > 2.0
    assert info["cost"] == info["layer_cost"] == 1.0
    assert info["localisation_error_m"] == 0.0  # ground truth; the cost came from the layer
    env.close()


def test_monitor_flag_in_info_follows_a_kidnapped_estimate(tmp_path, monkeypatch):
    # The alignability layers the monitor reads are cached; keep this test's cache apart.
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    env = small_env(
        localisation="mcl",
        mcl={"min_particles": 200, "max_particles": 300},
        monitor={"enabled": True, "period_steps": 1, "train_poses": 40},
        lidar={"beams": 180, "max_range_m": 8.0},  # CorAl needs denser clouds than 60 beams
    )
    _, info = env.reset(seed=0, options={"start": START, "goal": (8.0, 4.0)})
    assert info["monitor_flag"] is False and 0.0 <= info["monitor_risk"] < 0.5
    flags = [
        info["monitor_flag"]
        for _, _, info in rollout(env, 0, 20, {"start": START, "goal": (8.0, 4.0)})
    ]
    assert np.mean(flags) < 0.25  # tracking: scan-to-map CorAl finds most scans aligned
    # Kidnap the robot 0.3 m north: the estimate stays, the scan no longer fits the map there.
    env._sim.teleport(env._state.pose_true + np.array([0.0, 0.3, 0.0]))
    _, _, _, _, info = env.step(np.zeros(2))
    assert info["monitor_flag"] is True
    plain = small_env()
    _, info = plain.reset(seed=0)
    assert info["monitor_flag"] is False
    env.close()
    plain.close()
