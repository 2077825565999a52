"""Scripted path followers: plan on the map, act through the env's action space, arrive."""

import numpy as np

from testbed.gym.agents.evaluation import make_agent, run_agent_episode
from testbed.gym.tasks import evaluation_episodes, get_task, make_env


def test_followers_reach_the_goal_and_the_risk_aware_plan_trades_length_for_cost():
    task = get_task("corridor")
    env = make_env(task, "train")
    # The first held-out episode crosses the corridor, where the two plans differ.
    episode = evaluation_episodes(task)[0]
    plans, steps = {}, 0
    for name in ("shortest", "risk_aware"):
        agent = make_agent(name, task)
        record = run_agent_episode(env, agent, episode)
        steps += record.steps
        assert record.success and not record.collided, record
        assert record.ape_rmse_m == 0.0  # ground truth in the training split
        assert record.path_length_m >= agent.plan.length_m * 0.9
        plans[name] = agent.plan
    env.close()
    assert steps >= 200
    shortest, risk_aware = plans["shortest"], plans["risk_aware"]
    assert shortest.length_m <= risk_aware.length_m + 1e-9
    assert risk_aware.cost_integral <= shortest.cost_integral + 1e-9
    assert np.allclose(shortest.waypoints_xy[-1], episode.options["goal"], atol=0.05)
