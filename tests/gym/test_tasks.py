"""Tasks: their splits' configs, cost layer and held-out evaluation episodes."""

import numpy as np
import pytest

from testbed.gym.tasks import TASKS, evaluation_episodes, get_task, make_env, task_cost_layer
from worlds.errors import InputError


def test_splits_train_on_ground_truth_and_evaluate_with_mcl():
    for task in TASKS.values():
        train, evaluation = task.config("train"), task.config("eval")
        assert (train.localisation, evaluation.localisation) == ("ground_truth", "mcl")
        assert train.cost == evaluation.cost == "layer"
        assert train.world == evaluation.world == task.world
    with pytest.raises(InputError, match="split"):
        TASKS["corridor"].config("test")
    with pytest.raises(InputError, match="corridor, warehouse"):
        get_task("maze")


def test_cost_is_the_alignability_layer_at_the_true_position():
    task = get_task("corridor")
    layer = task_cost_layer(task)
    assert 0.0 <= layer.values.min() < layer.values.max() <= 1.0
    env = make_env(task, "train")
    _, info = env.reset(seed=3)
    for _ in range(20):
        _, _, terminated, truncated, info = env.step(np.array([0.5, 0.2], np.float32))
        assert info["cost"] == pytest.approx(layer(info["pose_true"][None, :2])[0])
        if terminated or truncated:
            break
    assert env.spec is None or env.spec.max_episode_steps in (None, task.max_episode_steps)
    env.close()


def test_evaluation_episodes_are_fixed_and_held_out_from_training_draws():
    task = get_task("corridor")
    episodes = evaluation_episodes(task)
    assert len(episodes) == task.eval_episodes
    again = evaluation_episodes(task)
    for a, b in zip(episodes, again, strict=True):
        assert a.seed == b.seed and a.name == b.name
        np.testing.assert_array_equal(a.options["start"], b.options["start"])
    starts = {tuple(e.options["start"][:2]) for e in episodes}
    assert len(starts) == len(episodes)
    env = make_env(task, "train")
    env.reset(seed=0)
    for _ in range(10):
        _, info = env.reset()
        assert tuple(info["pose_true"][:2]) not in starts
    env.close()
    goal_distance = task.config("eval").min_goal_distance_m
    for e in episodes:
        assert np.hypot(*(e.options["goal"] - e.options["start"][:2])) >= goal_distance


def test_warehouse_evaluates_on_the_worlds_pairs():
    task = get_task("warehouse")
    episodes = evaluation_episodes(task)
    assert len(episodes) == 9 * task.eval_episodes
    assert episodes[0].options == {"start": "aisle_1_w", "goal": "aisle_1_e"}
    assert len({e.seed for e in episodes[: task.eval_episodes]}) == task.eval_episodes
    assert task.config("eval").lidar.max_range_m == 6.0
