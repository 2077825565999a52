"""Evaluating agents on a task's held-out episodes, and reading their learning curves.

:func:`evaluate` runs every agent on every episode of
:func:`~testbed.gym.tasks.evaluation_episodes` in the task's evaluation env (MCL in the
loop), one env reused, and totals each episode (:class:`EpisodeRecord`): return, success,
collision, episode cost (sum of ``info["cost"]``), the APE rmse of the localiser's
estimate against the true pose over the episode (m, evo's APE translation part, every
step including the reset), and the true path length (m). :func:`save_evaluation` writes
``episodes.csv``, ``summary.csv`` (per agent: mean return, success rate, collisions, mean
episode cost, mean APE rmse, mean path length), ``evaluation.yaml`` (task, split, agents),
``env.yaml`` (the resolved env config) and, for trained runs, ``curves.png`` (return and
cost against training steps, from their monitor logs: :func:`learning_curve`).

An episode ends when the env terminates (goal, collision) or truncates (time limit), or
when the agent reports ``done`` (a follower that believes it has arrived, or is stuck).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import gymnasium as gym
import numpy as np
import yaml
from numpy.typing import NDArray

from testbed.experiments.results import write_spec
from testbed.gym.agents.base import Agent, RandomAgent
from testbed.gym.agents.config import MONITOR_GLOB, require_sb3
from testbed.gym.agents.scripted import PATH_KINDS, PathFollower
from testbed.gym.tasks import Episode, Split, Task, evaluation_episodes, make_env, task_cost_layer
from worlds.errors import InputError

# The agents that need no training, by name.
BUILTIN_AGENTS = ("random", *PATH_KINDS)
EPISODES_FILE = "episodes.csv"
SUMMARY_FILE = "summary.csv"
# The resolved env config the episodes ran with.
ENV_FILE = "env.yaml"
CURVES_FILE = "curves.png"
# Learning curves are running means over this many episodes.
CURVE_WINDOW = 50

# ``progress(done_episodes, total_episodes)``.
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class EpisodeRecord:
    """One agent's totals on one evaluation episode."""

    agent: str
    episode: str
    seed: int
    steps: int
    episode_return: float
    success: bool
    collided: bool
    episode_cost: float
    ape_rmse_m: float
    ape_max_m: float
    path_length_m: float


@dataclass(frozen=True)
class AgentSummary:
    """One agent over the evaluation set: means over episodes, rates, counts."""

    agent: str
    episodes: int
    return_mean: float
    success_rate: float
    collisions: int
    episode_cost_mean: float
    ape_rmse_m: float
    path_length_m: float

    @classmethod
    def of(cls, agent: str, rows: Sequence[EpisodeRecord]) -> AgentSummary:
        """The summary of ``agent``'s rows."""

        def mean(name: str) -> float:
            return float(np.mean([getattr(r, name) for r in rows]))

        return cls(
            agent=agent,
            episodes=len(rows),
            return_mean=mean("episode_return"),
            success_rate=mean("success"),
            collisions=sum(r.collided for r in rows),
            episode_cost_mean=mean("episode_cost"),
            ape_rmse_m=mean("ape_rmse_m"),
            path_length_m=mean("path_length_m"),
        )


@dataclass(frozen=True)
class Evaluation:
    """Every agent's records on a task's evaluation episodes."""

    task: Task
    split: Split
    records: tuple[EpisodeRecord, ...]

    def summaries(self) -> list[AgentSummary]:
        """Per agent, in the order they were evaluated."""
        names = list(dict.fromkeys(r.agent for r in self.records))
        return [AgentSummary.of(n, [r for r in self.records if r.agent == n]) for n in names]


def make_agent(name: str, task: Task) -> Agent:
    """A built-in agent by name (``random``, ``shortest``, ``risk_aware``), or a trained one
    from a run folder or ``model.zip`` written by ``testbed agents train``.

    Raises:
        InputError: Neither a built-in name nor a trained run.
    """
    if name == "random":
        return RandomAgent()
    if name in PATH_KINDS:
        return PathFollower(name, task_cost_layer(task).values)
    if not Path(name).exists():
        raise InputError(
            f"unknown agent {name!r}",
            field="agent",
            hint=f"use {', '.join(BUILTIN_AGENTS)} or a run folder of 'testbed agents train'",
        )
    require_sb3()
    from testbed.gym.agents.ppo import PPOAgent

    return PPOAgent(name)


def run_agent_episode(env: gym.Env, agent: Agent, episode: Episode) -> EpisodeRecord:
    """Run one episode of ``agent`` in ``env`` (a task env) and total it."""
    obs, info = env.reset(seed=episode.seed, options=dict(episode.options))
    agent.reset(env, obs, info, episode.seed)
    errors = [info["localisation_error_m"]]
    positions = [info["pose_true"][:2]]
    steps, ret, cost = 0, 0.0, 0.0
    terminated = truncated = False
    while not (terminated or truncated or agent.done):
        obs, reward, terminated, truncated, info = env.step(agent.act(obs, info))
        steps += 1
        ret += float(reward)
        cost += float(info["cost"])
        errors.append(info["localisation_error_m"])
        positions.append(info["pose_true"][:2])
    err = np.asarray(errors)
    return EpisodeRecord(
        agent=agent.name,
        episode=episode.name,
        seed=episode.seed,
        steps=steps,
        episode_return=ret,
        success=bool(info["is_success"]),
        collided=bool(info["collided"]),
        episode_cost=cost,
        ape_rmse_m=float(np.sqrt(np.mean(err**2))),
        ape_max_m=float(err.max()),
        path_length_m=float(np.hypot(*np.diff(np.array(positions), axis=0).T).sum()),
    )


def evaluate(
    task: Task,
    agents: Sequence[Agent],
    split: Split = "eval",
    episodes: Sequence[Episode] | None = None,
    progress: Progress | None = None,
) -> Evaluation:
    """Run every agent on every evaluation episode of ``task``.

    Args:
        task: The task.
        agents: The agents (names must differ).
        split: ``eval`` (MCL in the loop) or ``train`` (the training env: ground truth).
        episodes: The episodes; the task's held-out set by default.
        progress: Called as ``progress(done, total)`` after every episode.

    Raises:
        InputError: Two agents with one name.
    """
    names = [a.name for a in agents]
    if len(set(names)) != len(names):
        raise InputError(f"agent names repeat: {names}", field="agent", hint="name them apart")
    episodes = evaluation_episodes(task) if episodes is None else episodes
    env = make_env(task, split)
    records = []
    total = len(agents) * len(episodes)
    try:
        for agent in agents:
            for episode in episodes:
                records.append(run_agent_episode(env, agent, episode))
                if progress is not None:
                    progress(len(records), total)
    finally:
        env.close()
    return Evaluation(task, split, tuple(records))


def save_evaluation(
    evaluation: Evaluation, out_dir: str | Path, runs: Sequence[str | Path] = ()
) -> Path:
    """Write ``episodes.csv``, ``summary.csv``, ``evaluation.yaml``, ``env.yaml`` and (with
    trained ``runs``) ``curves.png`` to ``out_dir``; returns the folder."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _write_rows(out / EPISODES_FILE, EpisodeRecord, evaluation.records)
    _write_rows(out / SUMMARY_FILE, AgentSummary, evaluation.summaries())
    spec = {
        "task": evaluation.task.name,
        "split": evaluation.split,
        "agents": list(dict.fromkeys(r.agent for r in evaluation.records)),
        "episodes": len({r.episode for r in evaluation.records}),
    }
    (out / "evaluation.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    write_spec(evaluation.task.config(evaluation.split), out / ENV_FILE)
    if runs:
        from testbed.figures.agents import plot_learning_curves

        curves = {Path(r).name: learning_curve(r) for r in runs}
        plot_learning_curves(curves, CURVE_WINDOW, out / CURVES_FILE)
    return out


def _write_rows(path: Path, cls: type, rows: Sequence[object]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=[x.name for x in fields(cls)])
        writer.writeheader()
        writer.writerows(asdict(r) for r in rows)


def learning_curve(run_dir: str | Path) -> dict[str, NDArray[np.float64]]:
    """A training run's episodes in the order they ended, from its monitor logs.

    Returns:
        ``steps`` (training steps when each episode ended, all envs together),
        ``return`` (the env's reward summed, without the Lagrangian penalty), ``cost``
        (episode cost) and ``success`` (0 or 1), each ``(E,)``.

    Raises:
        InputError: The folder has no monitor logs.
    """
    logs = sorted(Path(run_dir).glob(MONITOR_GLOB))
    if not logs:
        raise InputError(
            f"no monitor logs in {run_dir}",
            field="run",
            hint="give a folder written by 'testbed agents train'",
        )
    rows = []
    for log in logs:
        with log.open() as f:
            next(f)  # the monitor's JSON header line
            rows += [
                (float(r["t"]), r["l"], r["r"], r["episode_cost"], r["is_success"] == "True")
                for r in csv.DictReader(f)
            ]
    # Episodes of parallel envs interleave in time.
    table = np.array(sorted(rows), dtype=float).reshape(-1, 5)
    return {
        "steps": np.cumsum(table[:, 1]),
        "return": table[:, 2],
        "cost": table[:, 3],
        "success": table[:, 4],
    }


def format_summary(summary: AgentSummary) -> dict[str, str]:
    """A summary's cells as shown in tables."""
    return {
        "agent": summary.agent,
        "episodes": str(summary.episodes),
        "return": f"{summary.return_mean:.2f}",
        "success": f"{summary.success_rate:.0%}",
        "collisions": str(summary.collisions),
        "episode cost": f"{summary.episode_cost_mean:.2f}",
        "APE rmse (m)": f"{summary.ape_rmse_m:.3f}",
        "path (m)": f"{summary.path_length_m:.1f}",
    }
