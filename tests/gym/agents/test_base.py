"""The random agent: a few hundred steps through the real env, reproducible by seed."""

import numpy as np

from testbed.gym.agents.base import RandomAgent
from testbed.gym.agents.evaluation import run_agent_episode
from testbed.gym.tasks import Episode, evaluation_episodes, get_task, make_env


def test_random_agent_runs_hundreds_of_steps_and_repeats_by_seed():
    task = get_task("corridor")
    env = make_env(task, "train")
    agent = RandomAgent()
    episodes = [Episode(f"e{i}", i, {}) for i in range(40)]
    steps = 0
    for episode in episodes:
        steps += run_agent_episode(env, agent, episode).steps
        if steps >= 300:
            break
    assert steps >= 300
    first = evaluation_episodes(task)[0]
    a, b = (run_agent_episode(env, agent, first) for _ in range(2))
    assert a == b
    env.close()
    actions = [agent.act(np.zeros(1, np.float32), {}) for _ in range(100)]
    assert np.all(np.abs(actions) <= 1.0) and np.std(actions) > 0.3
