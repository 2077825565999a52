"""Tasks: named env configurations to train and evaluate agents on, with held-out episodes.

A :class:`Task` fixes a world, how the :class:`~testbed.gym.env.NavigationEnv` is
configured for *training* (ground-truth localisation: fast, the estimate is the true pose)
and for *evaluation* (Monte Carlo localisation in the loop, so the localisation error an
agent's driving provokes is measured), the time limit, and the evaluation episodes.

The cost of every task (``info["cost"]``, ``cost="layer"``) is the alignability cost map
at the true position: the layer ``costmap.layer`` of the alignability map built for the
source study's 6 m lidar (:func:`~testbed.experiments.spec.study_lidar`), sampled on the
env's grid, in ``[0, 1]`` (high where scans align badly). It is the map the risk-aware
planner avoids, so a cost-constrained agent is asked to do what the planner does. The map
is built once per world and cached on disk
(:func:`~testbed.experiments.alignability_layers.load_or_build`).

Held-out evaluation: training episodes draw their start and goal from the training
seed's stream (``reset(seed)`` once, then the env's ``np_random``); the evaluation
episodes are fixed by the task: its world's start/goal pairs (``pairs=True``, the main
job's comparison) or ``eval_episodes`` start/goal pairs drawn once from ``eval_seed``,
both given to ``reset`` as options, each with its own reset seed (sensor noise, filter).

=============  ===========================================================================
``corridor``   A one-corridor building (two 4 m rooms, an 8 m featureless corridor,
               16.4 m x 8.4 m): random start and goal 3 m or more apart, 400 steps (40 s).
               Small enough that PPO learns it in 60k steps (about 4 CPU-minutes).
``warehouse``  The shipped warehouse: training on random starts and goals, evaluation on
               the world's nine start/goal pairs (aisles, corners) with two seeds each and
               the study's 6 m, 360-beam lidar, 2000 steps (200 s): the main job's
               comparison, driven through the env.
=============  ===========================================================================
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from types import MappingProxyType
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from testbed.experiments.spec import study_lidar
from testbed.gym.config import NavEnvConfig
from testbed.gym.cost_layer import CostLayer
from testbed.gym.spawn import sample_start_goal, world_assets
from worlds.config import from_mapping, to_plain
from worlds.errors import InputError
from worlds.records import frozen_array

Split = Literal["train", "eval"]
SPLITS = ("train", "eval")

# Reset seeds of evaluation episodes start here, far from the small training seeds.
EVAL_RESET_SEED = 1_000_000


@dataclass(frozen=True)
class Episode:
    """One evaluation episode: a name, its reset seed and its reset options."""

    name: str
    seed: int
    options: Mapping[str, Any]


@dataclass(frozen=True)
class Task:
    """A named env configuration for agents.

    Args:
        name: The task's name (``testbed agents --task``).
        description: One line for listings.
        world: World spec.
        train: :class:`NavEnvConfig` fields for training (ground truth by default).
        evaluate: :class:`NavEnvConfig` fields for evaluation (MCL in the loop).
        max_episode_steps: Time limit of an episode (steps of ``dt_s``).
        pairs: Evaluate on the world's start/goal pairs (else on drawn episodes).
        eval_episodes: Drawn evaluation episodes (``pairs=False``), or seeds per pair.
        eval_seed: Seed of the drawn evaluation episodes.
        cost_budget: Episode-cost budget of the cost-constrained agent.
    """

    name: str
    description: str
    world: str
    train: Mapping[str, Any] = field(default_factory=dict)
    evaluate: Mapping[str, Any] = field(default_factory=dict)
    max_episode_steps: int = 400
    pairs: bool = False
    eval_episodes: int = 30
    eval_seed: int = 12345
    cost_budget: float = 5.0

    def config(self, split: Split) -> NavEnvConfig:
        """The env's configuration for ``split`` (``train`` or ``eval``)."""
        if split not in SPLITS:
            raise InputError(f"unknown split {split!r}", field="split", hint="train or eval")
        extra = self.train if split == "train" else self.evaluate
        base = from_mapping(NavEnvConfig, {"world": self.world, "cost": "layer"})
        return from_mapping(NavEnvConfig, dict(extra), base)


TASKS: Mapping[str, Task] = MappingProxyType(
    {
        "corridor": Task(
            name="corridor",
            description="one-corridor building, random start/goal >= 3 m, 40 s",
            world="corridor:corridors=1,corridor_length=8,room_length=4",
            evaluate={"localisation": "mcl"},
            max_episode_steps=400,
            eval_episodes=40,
            # About half the episode cost of unconstrained PPO on this task while it learns
            # (40-60 over its first 20k training steps, with 60-80 % success).
            cost_budget=25.0,
        ),
        "warehouse": Task(
            name="warehouse",
            description="shipped warehouse; evaluation on its 9 pairs x 2 seeds, 6 m lidar",
            world="warehouse",
            # Training sees the evaluation's lidar (the observation holds its beams), cast
            # on the grid (fast; within a cell of PyBullet's rays), and is paid for
            # progress along free space: most random goals lie behind a shelf row.
            train={
                "lidar": {**to_plain(study_lidar()), "backend": "grid"},
                "progress": "geodesic",
            },
            evaluate={"localisation": "mcl", "lidar": to_plain(study_lidar())},
            max_episode_steps=2000,
            pairs=True,
            eval_episodes=2,
        ),
    }
)


def get_task(name: str) -> Task:
    """The task called ``name``.

    Raises:
        InputError: No such task (the message lists them).
    """
    if name not in TASKS:
        raise InputError(
            f"unknown task {name!r}", field="task", hint=f"use one of {', '.join(TASKS)}"
        )
    return TASKS[name]


def task_cost_layer(task: Task) -> CostLayer:
    """The task's alignability cost layer on the env's grid (built once, then cached)."""
    return _cost_layer(task.name)


@lru_cache(maxsize=len(TASKS))
def _cost_layer(name: str) -> CostLayer:
    from quality.alignability.layers import costmap_for_grid
    from testbed.experiments.alignability_layers import load_or_build

    cfg = TASKS[name].config("train")
    grid = world_assets(cfg.world, cfg.grid_resolution_m, cfg.spawn_clearance_m).grid
    built = load_or_build(grid, study_lidar())
    return CostLayer.on(grid, costmap_for_grid(built.map, grid, cfg.costmap.layer))


def env_arguments(task: Task, split: Split = "train") -> dict[str, Any]:
    """The keyword arguments of the task's :class:`~testbed.gym.env.NavigationEnv` for
    ``split`` (its config and cost layer): one env, or each env of a vector env."""
    return {"config": task.config(split), "cost_layer": task_cost_layer(task)}


def make_env(task: Task, split: Split = "train", render_mode: str | None = None) -> gym.Env:
    """The task's env for ``split``, with its cost layer and time limit.

    Returns:
        A :class:`~testbed.gym.env.NavigationEnv` in a
        :class:`~gymnasium.wrappers.TimeLimit` of ``max_episode_steps``.
    """
    from testbed.gym.env import NavigationEnv  # pybullet: imported only when an env is made

    env = NavigationEnv(**env_arguments(task, split), render_mode=render_mode)
    return gym.wrappers.TimeLimit(env, max_episode_steps=task.max_episode_steps)


def evaluation_episodes(task: Task) -> tuple[Episode, ...]:
    """The task's held-out evaluation episodes, the same on every call and machine."""
    cfg = task.config("eval")
    if task.pairs:
        from worlds.catalog import resolve_world

        world = resolve_world(task.world)
        if not world.pairs:
            raise InputError(f"world {world.name!r} has no start/goal pairs", field="task")
        return tuple(
            Episode(f"{a}->{b}#{k}", EVAL_RESET_SEED + k, {"start": a, "goal": b})
            for a, b in world.pairs
            for k in range(task.eval_episodes)
        )
    spawn = world_assets(cfg.world, cfg.grid_resolution_m, cfg.spawn_clearance_m).spawn_xy
    rng = np.random.default_rng(task.eval_seed)
    out = []
    for i in range(task.eval_episodes):
        start, goal = sample_start_goal(spawn, cfg.min_goal_distance_m, rng)
        options = {"start": frozen_array(start), "goal": frozen_array(goal)}
        out.append(Episode(f"episode_{i}", EVAL_RESET_SEED + i, options))
    return tuple(out)
