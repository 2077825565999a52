"""Vector envs: one seed, the same trajectories whatever the vectorisation; shared infos."""

from __future__ import annotations

import os
import signal

import gymnasium as gym
import numpy as np
import pytest
from helpers import box_world

import testbed  # noqa: F401  (registers the ids)
from testbed.gym.env import info_fields
from testbed.gym.vector import NavigationVectorEnv
from worlds.errors import InputError

# Short episodes, so the steps below cross several truncations and autoresets.
EPISODE_STEPS = 6
KWARGS = {"world": box_world(), "max_episode_steps": EPISODE_STEPS}


def actions(n_steps: int, n_envs: int) -> np.ndarray:
    """Seeded random actions, full speed ahead on average (some episodes hit a wall)."""
    rng = np.random.default_rng(5)
    a = rng.uniform(-1.0, 1.0, (n_steps, n_envs, 2)).astype(np.float32)
    a[..., 0] = np.abs(a[..., 0])
    return a


def trajectory(envs: gym.vector.VectorEnv, n_steps: int) -> list:
    obs, info = envs.reset(seed=11)
    out = [(obs, info)]
    for a in actions(n_steps, envs.num_envs):
        obs, reward, terminated, truncated, info = envs.step(a)
        out.append((obs, reward, terminated, truncated, info))
    envs.close()
    return out


def assert_same(run_a: list, run_b: list) -> None:
    for step_a, step_b in zip(run_a, run_b, strict=True):
        *arrays_a, info_a = step_a
        *arrays_b, info_b = step_b
        for x, y in zip(arrays_a, arrays_b, strict=True):
            np.testing.assert_array_equal(x, y)
            assert x.dtype == y.dtype
        assert sorted(info_a) == sorted(info_b)
        for key in info_a:
            np.testing.assert_array_equal(info_a[key], info_b[key], err_msg=key)


@pytest.mark.parametrize("info", ["full", "lean"])
def test_same_seed_same_trajectories_whatever_the_vectorisation(info):
    n_steps = 3 * EPISODE_STEPS
    reference = trajectory(
        gym.make_vec("testbed/World-v0", 3, vectorization_mode="sync", info=info, **KWARGS),
        n_steps,
    )
    # Autoresets happened: some step was truncated, and the step after it reset.
    assert any(step[3].any() for step in reference[1:])
    for workers in (1, 2, 3):
        envs = gym.make_vec(
            "testbed/World-v0",
            3,
            vectorization_mode="vector_entry_point",
            workers=workers,
            info=info,
            **KWARGS,
        )
        assert isinstance(envs, NavigationVectorEnv)
        assert_same(reference, trajectory(envs, n_steps))
    async_envs = gym.make_vec(
        "testbed/World-v0", 3, vectorization_mode="async", info=info, **KWARGS
    )
    assert_same(reference, trajectory(async_envs, n_steps))


def test_lean_infos_carry_only_the_training_scalars():
    envs = NavigationVectorEnv(2, info="lean", **KWARGS)
    _, info = envs.reset(seed=0)
    _, _, _, _, info = envs.step(np.zeros((2, 2)))
    keys = {"cost", "localisation_error_m", "is_success", "collided"}
    assert set(info) == keys | {f"_{k}" for k in keys}
    envs.close()


def test_info_fields_name_every_key_of_the_env_info():
    env = gym.make(
        "testbed/World-v0", world=box_world(), cost="layer", cost_layer=lambda xy: 0.0 * xy[:, 0]
    )
    _, info = env.reset(seed=0)
    fields = info_fields(env.unwrapped.config, has_layer=True)
    assert set(fields) == set(info)
    for key, (dtype, shape) in fields.items():
        value = np.asarray(info[key])
        assert value.shape == shape
        np.testing.assert_array_equal(value.astype(dtype), value, err_msg=key)
    env.close()


def test_bad_arguments_and_worker_errors_fail_clearly():
    with pytest.raises(InputError, match="workers"):
        NavigationVectorEnv(2, workers=3, **KWARGS)
    with pytest.raises(InputError, match="workers"):
        NavigationVectorEnv(2, workers=0, **KWARGS)
    with pytest.raises(InputError, match="render_mode"):
        NavigationVectorEnv(2, workers=2, render_mode="human", **KWARGS)
    envs = NavigationVectorEnv(2, workers=2, **KWARGS)
    envs.reset(seed=0)
    with pytest.raises(InputError, match="actions"):
        envs.step(np.zeros((3, 2)))
    with pytest.raises(RuntimeError, match="worker failed"):  # env 1 is in the worker
        envs.reset(seed=[0, -1])
    with pytest.raises(InputError, match=r"options\.start"):
        envs.reset(options={"start": (3.0, 2.0, 0.0)})  # inside the shelf at (3, 2)
    envs.close()
    assert all(not p.is_alive() for p in envs._procs)


def test_a_failing_or_dead_worker_is_reported_not_waited_for():
    envs = NavigationVectorEnv(2, workers=2, **KWARGS)
    envs.reset(seed=0)
    with pytest.raises(RuntimeError, match=r"worker failed:(.|\n)*InputError"):
        envs.step(np.array([[0.1, 0.0], [np.nan, 0.0]]))  # env 1 steps in the worker
    envs.step(np.zeros((2, 2)))  # the workers still serve
    os.kill(envs._procs[0].pid, signal.SIGKILL)
    with pytest.raises(RuntimeError, match="worker died"):
        envs.step(np.zeros((2, 2)))
    envs.close()


def test_default_vector_mode_renders_every_env_as_sync_does():
    envs = gym.make_vec("testbed/World-v0", 3, render_mode="rgb_array", workers=2, **KWARGS)
    sync = gym.make_vec(
        "testbed/World-v0", 3, vectorization_mode="sync", render_mode="rgb_array", **KWARGS
    )
    assert isinstance(envs.unwrapped, NavigationVectorEnv)
    for v in (envs, sync):
        v.reset(seed=2)
        v.step(np.full((3, 2), 0.5))
    frames, expected = envs.render(), sync.render()
    assert len(frames) == 3
    for frame, other in zip(frames, expected, strict=True):
        np.testing.assert_array_equal(frame, other)
    envs.close()
    sync.close()
