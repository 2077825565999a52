"""PPO on the block vector env: the same steps and infos as DummyVecEnv, the same training
run as ``sync`` whatever the workers, wrappers' attributes set in workers, monitor logs
per env, clear errors (skipped without Stable-Baselines3)."""

import csv
import dataclasses
import os
import signal

import gymnasium as gym
import numpy as np
import pytest
from helpers import hide_gym_namespace

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.monitor import Monitor

import testbed.gym.tasks as tasks
from testbed.gym.agents.block_vec_env import BlockVecEnv
from testbed.gym.agents.config import TrainConfig
from testbed.gym.agents.ppo import EpisodeCost, make_model, train
from worlds.errors import InputError

# Episodes of 10 steps, so two rollouts of 16 steps cross truncations and autoresets.
EPISODE_STEPS = 10
SHORT = {
    "steps": 96,
    "n_steps": 16,
    "batch_size": 16,
    "n_epochs": 1,
    "checkpoint_every": 48,
    "n_envs": 3,
}


@pytest.fixture(autouse=True)
def _short_episodes(monkeypatch):
    hide_gym_namespace(monkeypatch)
    short = dataclasses.replace(tasks.TASKS["corridor"], max_episode_steps=EPISODE_STEPS)
    monkeypatch.setattr(tasks, "TASKS", {"corridor": short})


def _blocks(workers: int, **fields) -> dict:
    return {"vectorisation": "blocks", "workers": workers, **fields}


def _actions(n_steps: int, n_envs: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.uniform(-1.0, 1.0, (n_steps, n_envs, 2)).astype(np.float32)


def _monitor_rows(run_dir, i: int) -> list[list[str]]:
    """Env ``i``'s monitor log without its wall-clock header line and ``t`` column."""
    with (run_dir / f"env{i}.monitor.csv").open() as f:
        rows = list(csv.reader(f))[1:]
    t = rows[0].index("t")
    return [row[:t] + row[t + 1 :] for row in rows]


@pytest.mark.parametrize("workers", [1, 2])
def test_steps_and_infos_are_dummy_vec_envs(tmp_path, workers):
    config = TrainConfig(agent="ppo_lagrangian", **SHORT)
    sync = make_model(config, tmp_path / "sync").get_env()
    blocks = make_model(dataclasses.replace(config, **_blocks(workers)), tmp_path / "b").get_env()
    assert isinstance(blocks, BlockVecEnv)
    for vec in (sync, blocks):
        vec.seed(5)
    np.testing.assert_array_equal(sync.reset(), blocks.reset())
    ended = 0
    for a in _actions(2 * EPISODE_STEPS, 3):
        expected, got = sync.step(a), blocks.step(a)
        for x, y in zip(expected[:3], got[:3], strict=True):
            np.testing.assert_array_equal(x, y)
            assert x.dtype == y.dtype
        for info, other in zip(expected[3], got[3], strict=True):
            assert sorted(info) == sorted(other)
            for key, value in info.items():
                if key == "episode":  # Monitor's summary: the same but for wall-clock "t"
                    ended += 1
                    assert {**value, "t": 0} == {**other[key], "t": 0}
                else:
                    np.testing.assert_array_equal(value, other[key], err_msg=key)
    assert ended == 2 * 3  # every env ended two episodes (truncated)
    assert blocks.env_is_wrapped(Monitor) == [True] * 3
    sync.close()
    blocks.close()


def test_training_is_syncs_run_whatever_the_workers(tmp_path):
    """PPO-Lagrangian with a zero budget: the multiplier set after the first rollout
    penalises the second's rewards, in every env, so the runs agree only if it reached
    the envs in the workers."""
    config = {"agent": "ppo_lagrangian", "cost_budget": 0.0, "seed": 2, **SHORT}
    runs = {
        name: train(TrainConfig(**config, **extra), tmp_path / name)
        for name, extra in [("sync", {}), *((f"w{w}", _blocks(w)) for w in (1, 2, 3))]
    }
    reference = runs.pop("sync")
    assert len(reference.multipliers) == 2 and reference.multipliers[0] > 0.0
    params = [p.detach().numpy() for p in reference.model.policy.parameters()]
    for run in runs.values():
        assert run.multipliers == reference.multipliers
        for a, b in zip(params, run.model.policy.parameters(), strict=True):
            np.testing.assert_array_equal(a, b.detach().numpy())
        assert (run.out_dir / "lagrange.csv").read_text() == (
            reference.out_dir / "lagrange.csv"
        ).read_text()
        assert sorted(p.name for p in (run.out_dir / "checkpoints").iterdir()) == [
            "model_48_steps.zip",
            "model_96_steps.zip",
        ]
        # A monitor log per env, written where the env was stepped, one row per episode.
        for i in range(3):
            rows = _monitor_rows(run.out_dir, i)
            assert rows[0] == ["r", "l", "episode_cost", "is_success"]
            assert len(rows) == 1 + 96 // 3 // EPISODE_STEPS
            assert rows == _monitor_rows(reference.out_dir, i)


def test_set_attr_reaches_the_penalty_of_every_env(tmp_path):
    config = TrainConfig(agent="ppo_lagrangian", **_blocks(2), **SHORT)
    plain = make_model(config, tmp_path / "plain").get_env()
    penalised = make_model(config, tmp_path / "penalised").get_env()
    penalised.set_attr("multiplier", 1.0)
    assert penalised.get_attr("multiplier") == [1.0, 1.0, 1.0]
    assert plain.get_attr("multiplier", indices=[2]) == [0.0]
    for vec in (plain, penalised):
        vec.seed(2)  # every env starts where the cost layer is positive
        vec.reset()
    costs = np.zeros(3)
    for a in _actions(EPISODE_STEPS, 3):
        _, reward, _, infos = plain.step(a)
        _, penalised_reward, _, _ = penalised.step(a)
        cost = np.array([info["cost"] for info in infos])
        np.testing.assert_allclose(penalised_reward, (reward - cost) / 2.0, rtol=1e-6)
        costs += cost
    assert np.all(costs > 0.0)  # env 2, stepped by the worker, was penalised too
    plain.close()
    penalised.close()


def test_bad_workers_and_failing_workers_fail_clearly(tmp_path):
    with pytest.raises(InputError, match=r"agents\.workers"):
        train(TrainConfig(**{**SHORT, **_blocks(4)}), tmp_path / "run")
    assert not (tmp_path / "run").exists()  # nothing half-written
    with pytest.raises(InputError, match=r"agents\.workers"):
        TrainConfig(**_blocks(0))
    vec = make_model(TrainConfig(**{**SHORT, **_blocks(2)}), tmp_path / "ok").get_env()
    vec.reset()
    with pytest.raises(RuntimeError, match="worker failed"):
        vec.env_method("no_such_method", indices=[2])  # env 2 lives in the worker
    vec.step(np.zeros((3, 2), np.float32))  # the worker still serves
    os.kill(vec.envs._procs[0].pid, signal.SIGKILL)
    with pytest.raises(RuntimeError, match="worker died"):
        vec.step(np.zeros((3, 2), np.float32))
    vec.close()


def test_an_env_failing_in_a_worker_stops_training_with_its_error(tmp_path, monkeypatch):
    parent = os.getpid()

    def step(self: gym.Wrapper, action):
        if os.getpid() != parent:
            raise ValueError("a broken env")
        return gym.Wrapper.step(self, action)

    monkeypatch.setattr(EpisodeCost, "step", step)  # forked workers inherit it
    with pytest.raises(RuntimeError, match=r"worker failed(.|\n)*a broken env"):
        train(TrainConfig(**{**SHORT, **_blocks(2)}), tmp_path / "run")
    assert (tmp_path / "run" / "env2.monitor.csv").is_file()
    assert not (tmp_path / "run" / "model.zip").exists()
