"""PPO, PPO-Lagrangian and PPO-PID-Lagrangian: seeded training repeats, checkpoints reload
identically, the multiplier rises while the cost exceeds the budget, several seeds pool
into one evaluation and one set of curves (skipped without Stable-Baselines3)."""

import numpy as np
import pytest
from helpers import hide_gym_namespace

pytest.importorskip("stable_baselines3")

from testbed.gym.agents.config import TrainConfig
from testbed.gym.agents.curves import learning_curve, seed_curves
from testbed.gym.agents.evaluation import evaluate, make_agents, save_evaluation
from testbed.gym.agents.ppo import LAGRANGE_COLUMNS, LagrangianPenalty, PPOAgent, train
from testbed.gym.tasks import evaluation_episodes, get_task, make_env

# Two rollouts of 64 steps: seconds, yet every part of training runs.
SHORT = {"steps": 128, "n_steps": 64, "batch_size": 32, "n_epochs": 2, "checkpoint_every": 64}


@pytest.fixture(autouse=True)
def _no_gym_namespace(monkeypatch):
    hide_gym_namespace(monkeypatch)


def _parameters(model):
    return [p.detach().numpy().copy() for p in model.policy.parameters()]


@pytest.mark.slow
def test_training_is_deterministic_for_a_seed(tmp_path):
    runs = [
        train(TrainConfig(seed=s, **SHORT), tmp_path / f"run{i}") for i, s in enumerate((3, 3, 4))
    ]
    same, other = _parameters(runs[0].model), _parameters(runs[2].model)
    for a, b in zip(same, _parameters(runs[1].model), strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in zip(same, other, strict=True))
    curves = [learning_curve(r.out_dir) for r in runs[:2]]
    for key in ("steps", "return", "cost"):
        np.testing.assert_array_equal(curves[0][key], curves[1][key])
    assert runs[0].steps == 128 and (runs[0].out_dir / "config.yaml").is_file()


def test_a_saved_checkpoint_reloads_and_evaluates_identically(tmp_path, monkeypatch):
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path / "tmp"))
    result = train(TrainConfig(seed=1, **SHORT), tmp_path / "run")
    # SB3's statistics land in the run's folder, one row per rollout, none in the tmp dir.
    assert len((result.out_dir / "progress.csv").read_text().splitlines()) == 1 + 2
    assert not list((tmp_path / "tmp").glob("SB3-*"))
    assert all(f.file.closed for f in result.model.logger.output_formats)  # no leaked handle
    task = get_task("corridor")
    episodes = evaluation_episodes(task)[:1]
    live = evaluate(task, [PPOAgent.from_model(result.model, "live")], "train", episodes)
    saved = evaluate(task, [PPOAgent(result.out_dir, "saved")], "train", episodes)
    (a,), (b,) = live.records, saved.records
    assert a.steps > 0
    assert {**a.__dict__, "agent": "", "run": ""} == {**b.__dict__, "agent": "", "run": ""}
    # Checkpoints are taken as their step count is reached, before that rollout's update.
    checkpoints = sorted((result.out_dir / "checkpoints").glob("*.zip"))
    assert [p.name for p in checkpoints] == ["model_128_steps.zip", "model_64_steps.zip"]
    first = PPOAgent(checkpoints[1])
    obs = np.full(first.model.observation_space.shape, 0.5, np.float32)
    assert np.all(np.abs(first.act(obs, {})) <= 1.0)


def test_lagrangian_penalty_and_multiplier(tmp_path):
    task = get_task("corridor")
    plain, penalised = make_env(task), LagrangianPenalty(make_env(task), multiplier=1.0)
    plain.reset(seed=5)
    penalised.reset(seed=5)
    action = np.array([0.6, 0.1], np.float32)
    for _ in range(10):
        _, r, *_, info = plain.step(action)
        _, r_pen, *_ = penalised.step(action)
        assert r_pen == pytest.approx((r - info["cost"]) / 2.0)
    plain.close()
    penalised.close()
    # With a zero budget every rollout with an episode of positive cost raises it.
    config = TrainConfig(agent="ppo_lagrangian", seed=0, cost_budget=0.0, **SHORT)
    result = train(config, tmp_path / "lag")
    history = np.array(result.multipliers)
    assert len(history) >= 1 and history[0] > 0.0 and np.all(np.diff(history) >= 0.0)
    lines = (tmp_path / "lag" / "lagrange.csv").read_text().splitlines()
    assert lines[0] == ",".join(LAGRANGE_COLUMNS)
    assert len(lines) == 1 + len(history)


@pytest.mark.slow
def test_pid_lagrangian_training_is_deterministic_and_its_runs_pool(tmp_path):
    # A zero budget: the first update that sees an episode with cost raises the multiplier.
    config = TrainConfig(agent="ppo_pid_lagrangian", step_cost_budget=0.0, seed=0, **SHORT)
    runs = [train(config, tmp_path / f"run{i}") for i in range(2)]
    for a, b in zip(_parameters(runs[0].model), _parameters(runs[1].model), strict=True):
        np.testing.assert_array_equal(a, b)
    assert runs[0].multipliers == runs[1].multipliers and runs[0].multipliers[0] > 0.0
    logs = [(r.out_dir / "lagrange.csv").read_text() for r in runs]
    assert logs[0] == logs[1] and logs[0].count("\n") == 1 + len(runs[0].multipliers)
    # Two runs under one label: each drives the episode, the summary pools them.
    task = get_task("corridor")
    episodes = evaluation_episodes(task)[:1]
    agents = make_agents(f"pid={runs[0].out_dir},{runs[1].model_path}", task)
    result = evaluate(task, agents, "train", episodes)
    (summary,) = result.summaries()
    assert summary.agent == "pid" and summary.runs == 2 and summary.episodes == 2
    assert summary.episode_cost_std == 0.0 and summary.success_std == 0.0  # the same run
    folder = save_evaluation(result, tmp_path / "eval")
    assert (folder / "curves.png").is_file() and (folder / "paths.png").is_file()
    curves = seed_curves([r.out_dir for r in runs], points=5)
    assert curves.runs == 2 and np.all(curves.std["cost"] == 0.0)
    assert np.all(np.diff(curves.steps) >= 0.0) and curves.steps[-1] <= 128
