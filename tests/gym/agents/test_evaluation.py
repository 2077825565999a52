"""Evaluation: per-episode totals, the files written, learning curves, agent names."""

import csv

import numpy as np
import pytest

from testbed.experiments.spec import load_spec
from testbed.gym.agents.curves import running_mean
from testbed.gym.agents.evaluation import evaluate, make_agent, make_agents, save_evaluation
from testbed.gym.config import NavEnvConfig
from testbed.gym.tasks import evaluation_episodes, get_task
from worlds.errors import InputError


def test_evaluation_with_mcl_measures_localisation_error_and_writes_tables(tmp_path):
    task = get_task("corridor")
    episodes = evaluation_episodes(task)[:2]
    agents = [make_agent("random", task), make_agent("shortest", task)]
    result = evaluate(task, agents, "eval", episodes)
    assert len(result.records) == 4
    for r in result.records:
        assert r.steps > 0 and r.path_length_m > 0.0
        assert 0.0 < r.ape_rmse_m <= r.ape_max_m  # MCL in the loop: a real error
        assert r.episode_cost > 0.0
    shortest = result.summaries()[1]
    assert shortest.agent == "shortest" and shortest.success_rate == 1.0
    folder = save_evaluation(result, tmp_path / "eval")
    with (folder / "summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["agent"] for r in rows] == ["random", "shortest"]
    assert float(rows[1]["success_rate"]) == 1.0
    assert (folder / "episodes.csv").read_text().count("\n") == 5
    assert (folder / "paths.png").is_file() and not (folder / "curves.png").exists()
    assert [len(p) for p in result.paths] == [r.steps + 1 for r in result.records]
    env = load_spec(NavEnvConfig, folder / "env.yaml")
    assert env.localisation == "mcl" and env.world == task.world
    with pytest.raises(InputError, match="repeat"):
        evaluate(task, [agents[0], agents[0]], "eval", episodes)
    with pytest.raises(InputError, match="unknown agent"):
        make_agent("nobody", task)
    with pytest.raises(InputError, match="label=run"):
        make_agents("ppo=", task)


def test_running_mean():
    np.testing.assert_allclose(running_mean(np.array([1.0, 3.0, 5.0, 7.0]), 2), [1, 2, 4, 6])
    assert running_mean(np.zeros(0), 3).shape == (0,)
