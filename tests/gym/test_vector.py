"""Vector envs: one seed, the same trajectories whatever the vectorisation; shared infos."""

from __future__ import annotations

import os
import signal
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from helpers import box_world

import testbed  # noqa: F401  (registers the ids)
from testbed.gym.config import NavEnvConfig
from testbed.gym.env import NavigationEnv, info_fields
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
        assert_same_info(info_a, info_b)


def assert_same_info(info_a: dict, info_b: dict) -> None:
    """Batched infos equal key by key, nested ones and object arrays (final_obs) included."""
    assert sorted(info_a) == sorted(info_b)
    for key, a in info_a.items():
        b = info_b[key]
        if isinstance(a, dict):
            assert_same_info(a, b)
            continue
        assert a.dtype == b.dtype, key
        if a.dtype == object:
            for x, y in zip(a, b, strict=True):
                assert (x is None) == (y is None), key
                np.testing.assert_array_equal(x, y, err_msg=key)
        else:
            np.testing.assert_array_equal(a, b, err_msg=key)


class EpisodeSummary(gym.Wrapper):
    """Adds ``info["episode"] = {"steps", "env"}`` on an episode's last step (a nested info
    key beyond the vector env's shared fields)."""

    def __init__(self, env: gym.Env, index: int) -> None:
        super().__init__(env)
        self.index, self.steps = index, 0

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        self.steps = 0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        if terminated or truncated:
            info["episode"] = {"steps": self.steps, "env": self.index}
        return obs, reward, terminated, truncated, info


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


@pytest.mark.parametrize("mode", [gym.vector.AutoresetMode.NEXT_STEP, "SameStep"])
def test_wrapped_envs_and_same_step_autoreset_as_sync_vector_env_gives_them(mode):
    """Per-env wrappers run where their env is stepped; their extra info keys, and in
    SAME_STEP mode the final observations and infos, come out as SyncVectorEnv gives them."""
    n_steps = 3 * EPISODE_STEPS
    make = [
        lambda i=i: EpisodeSummary(
            gym.wrappers.TimeLimit(NavigationEnv(world=box_world()), EPISODE_STEPS), i
        )
        for i in range(3)
    ]
    reference = trajectory(gym.vector.SyncVectorEnv(make, autoreset_mode=mode), n_steps)
    # Episodes ended: their summaries sit in the info (NEXT_STEP) or its final_info.
    infos = [step[4].get("final_info", step[4]) for step in reference[1:]]
    assert sum("episode" in info for info in infos) >= 2
    assert ("final_obs" in reference[EPISODE_STEPS][4]) == (mode == "SameStep")
    for workers in (1, 2, 3):
        envs = NavigationVectorEnv(
            3,
            workers=workers,
            max_episode_steps=EPISODE_STEPS,
            autoreset_mode=mode,
            wrap=EpisodeSummary,
            world=box_world(),
        )
        assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode(mode)
        assert_same(reference, trajectory(envs, n_steps))


def test_per_env_infos_and_calls_reach_the_envs_in_workers():
    kwargs = {"world": box_world(), "max_episode_steps": EPISODE_STEPS, "wrap": EpisodeSummary}
    envs = NavigationVectorEnv(3, workers=2, autoreset_mode="SameStep", **kwargs)
    batched = NavigationVectorEnv(3, workers=2, autoreset_mode="SameStep", **kwargs)
    _, infos = envs.reset_per_env(seed=4)
    _, info = batched.reset(seed=4)
    ended = 0
    for a in actions(2 * EPISODE_STEPS, 3):
        *arrays, infos = envs.step_per_env(a)
        *batched_arrays, info = batched.step(a)
        for x, y in zip(arrays, batched_arrays, strict=True):
            np.testing.assert_array_equal(x, y)
        for i, env_info in enumerate(infos):
            keys = [k for k in info if not k.startswith("_") and info[f"_{k}"][i]]
            assert sorted(env_info) == sorted(keys)
            for k in keys:
                if k == "final_info":
                    ended += 1
                    assert set(env_info[k]) == {*info_fields(NavEnvConfig(), False), "episode"}
                    assert env_info[k]["episode"] == {"steps": EPISODE_STEPS, "env": i}
                else:
                    np.testing.assert_array_equal(env_info[k], info[k][i], err_msg=k)
    assert ended == 6
    # The outermost wrapper of each env, set and read where it is stepped (env 2: a worker).
    assert envs.call_each(_steps) == [0, 0, 0]
    envs.call_each(_set_index, indices=[2, 0])
    assert envs.call_each(_index, indices=[2, 1]) == [-1, 1]
    with pytest.raises(RuntimeError, match="worker failed"):
        envs.call_each(_steps_per_second, indices=[2])
    envs.close()
    batched.close()


class LargeInfo(gym.Wrapper):
    """Adds a 0.8 MB array to every step's info: notes larger than a pipe's buffer."""

    def __init__(self, env: gym.Env, index: int) -> None:
        super().__init__(env)

    def step(self, action: Any) -> tuple:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "large": np.full(100_000, 1.0)}


def test_notes_larger_than_a_pipe_buffer_come_through():
    envs = NavigationVectorEnv(2, workers=2, wrap=LargeInfo, **KWARGS)
    envs.reset(seed=0)
    for _ in range(3):
        *_, info = envs.step(np.zeros((2, 2)))
        assert info["large"].shape == (2, 100_000) and info["_large"].all()
    envs.close()


def _steps(env: gym.Env) -> int:
    return env.steps


def _index(env: gym.Env) -> int:
    return env.index


def _set_index(env: gym.Env) -> None:
    env.index = -1


def _steps_per_second(env: gym.Env) -> float:
    return env.steps / 0


def test_bad_autoreset_mode_fails_clearly():
    with pytest.raises(InputError, match="autoreset_mode"):
        NavigationVectorEnv(2, autoreset_mode="Disabled", **KWARGS)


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
