"""Evaluating agents on a task's held-out episodes, and reading their learning curves.

:func:`evaluate` runs every agent on every episode of
:func:`~testbed.gym.tasks.evaluation_episodes` in the task's evaluation env (MCL in the
loop), one env reused, and totals each episode (:class:`EpisodeRecord`): return, success,
collision, episode cost (sum of ``info["cost"]``), the APE rmse of the localiser's
estimate against the true pose over the episode (m, evo's APE translation part, every
step including the reset), and the true path length (m). A trained agent may be several
runs (training seeds) under one label (``label=run1,run2,run3``, :func:`make_agents`):
each run drives every episode, and the summary pools them. :func:`save_evaluation`
writes ``episodes.csv`` (one row per agent, run and episode), ``summary.csv`` (per agent:
mean return, success rate, collisions, mean episode cost, mean APE rmse, mean path
length over all its runs' episodes, and the standard deviation over runs of the
per-run success rate, episode cost and APE), ``evaluation.yaml`` (task, split, agents),
``env.yaml`` (the resolved env config), ``paths.png`` (every driven path on the task's
cost map, a panel per agent) and, for trained runs, ``curves.png`` (return, success and
cost against training steps, mean and std over each agent's runs:
:func:`~testbed.gym.agents.curves.seed_curves`).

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
from testbed.gym.agents.config import require_sb3
from testbed.gym.agents.curves import (
    CURVE_WINDOW,
    labelled_runs,
    seed_curves,
    trained_run_dir,
)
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
PATHS_FILE = "paths.png"

# ``progress(done_episodes, total_episodes)``.
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class EpisodeRecord:
    """One agent's totals on one evaluation episode (``run``: its training run, if any)."""

    agent: str
    run: str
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
    """One agent over the evaluation set: means over all its runs' episodes, rates,
    counts, and the standard deviations over its runs of the per-run means (0 for one
    run)."""

    agent: str
    runs: int
    episodes: int
    return_mean: float
    success_rate: float
    success_std: float
    collisions: int
    episode_cost_mean: float
    episode_cost_std: float
    ape_rmse_m: float
    ape_rmse_std: float
    path_length_m: float

    @classmethod
    def of(cls, agent: str, rows: Sequence[EpisodeRecord]) -> AgentSummary:
        """The summary of ``agent``'s rows."""
        runs = list(dict.fromkeys(r.run for r in rows))

        def mean(name: str) -> float:
            return float(np.mean([getattr(r, name) for r in rows]))

        def std(name: str) -> float:
            per_run = [np.mean([getattr(r, name) for r in rows if r.run == u]) for u in runs]
            return float(np.std(per_run))

        return cls(
            agent=agent,
            runs=len(runs),
            episodes=len(rows),
            return_mean=mean("episode_return"),
            success_rate=mean("success"),
            success_std=std("success"),
            collisions=sum(r.collided for r in rows),
            episode_cost_mean=mean("episode_cost"),
            episode_cost_std=std("episode_cost"),
            ape_rmse_m=mean("ape_rmse_m"),
            ape_rmse_std=std("ape_rmse_m"),
            path_length_m=mean("path_length_m"),
        )


@dataclass(frozen=True)
class Evaluation:
    """Every agent's records on a task's evaluation episodes, and the true ``(N, 2)``
    positions of each record's episode (``paths[i]`` for ``records[i]``)."""

    task: Task
    split: Split
    records: tuple[EpisodeRecord, ...]
    paths: tuple[NDArray[np.float64], ...]

    def summaries(self) -> list[AgentSummary]:
        """Per agent, in the order they were evaluated."""
        names = list(dict.fromkeys(r.agent for r in self.records))
        return [AgentSummary.of(n, [r for r in self.records if r.agent == n]) for n in names]


def make_agent(name: str, task: Task) -> Agent:
    """A built-in agent by name (``random``, ``shortest``, ``risk_aware``), or a trained one
    from a run folder, ``model.zip`` or checkpoint written by ``testbed agents train``.

    Raises:
        InputError: Neither a built-in name nor a trained run.
    """
    if name == "random":
        return RandomAgent()
    if name in PATH_KINDS:
        return PathFollower(name, task_cost_layer(task).values)
    return _trained(name, None)


def make_agents(spec: str, task: Task) -> list[Agent]:
    """The agents of one ``--agent`` value: :func:`make_agent`'s, or ``label=run,run,...``
    (several runs, e.g. training seeds, evaluated under one label and pooled).

    Raises:
        InputError: An empty label or run list, or a run that is no trained run.
    """
    if "=" not in spec:
        return [make_agent(spec, task)]
    label, names = labelled_runs(spec, "agent")
    return [_trained(n, label) for n in names]


def _trained(name: str, label: str | None) -> Agent:
    if not Path(name).exists():
        raise InputError(
            f"unknown agent {name!r}",
            field="agent",
            hint=f"use {', '.join(BUILTIN_AGENTS)} or a run folder of 'testbed agents train'",
        )
    require_sb3()
    from testbed.gym.agents.ppo import PPOAgent

    return PPOAgent(name, label)


def run_agent_episode(env: gym.Env, agent: Agent, episode: Episode) -> EpisodeRecord:
    """Run one episode of ``agent`` in ``env`` (a task env) and total it."""
    return drive_episode(env, agent, episode)[0]


def drive_episode(
    env: gym.Env, agent: Agent, episode: Episode
) -> tuple[EpisodeRecord, NDArray[np.float64]]:
    """Run one episode of ``agent`` in ``env``: its totals and its ``(N, 2)`` true
    positions (the reset's first)."""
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
    xy = np.array(positions)
    record = EpisodeRecord(
        agent=agent.name,
        run=str(getattr(agent, "run", "")),
        episode=episode.name,
        seed=episode.seed,
        steps=steps,
        episode_return=ret,
        success=bool(info["is_success"]),
        collided=bool(info["collided"]),
        episode_cost=cost,
        ape_rmse_m=float(np.sqrt(np.mean(err**2))),
        ape_max_m=float(err.max()),
        path_length_m=float(np.hypot(*np.diff(xy, axis=0).T).sum()),
    )
    return record, xy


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
        agents: The agents (names, or runs of one name, must differ).
        split: ``eval`` (MCL in the loop) or ``train`` (the training env: ground truth).
        episodes: The episodes; the task's held-out set by default.
        progress: Called as ``progress(done, total)`` after every episode.

    Raises:
        InputError: Two agents with one name and run.
    """
    names = [(a.name, str(getattr(a, "run", ""))) for a in agents]
    if len(set(names)) != len(names):
        raise InputError(f"agent names repeat: {names}", field="agent", hint="name them apart")
    episodes = evaluation_episodes(task) if episodes is None else episodes
    env = make_env(task, split)
    records, paths = [], []
    total = len(agents) * len(episodes)
    try:
        for agent in agents:
            for episode in episodes:
                record, xy = drive_episode(env, agent, episode)
                records.append(record)
                paths.append(xy)
                if progress is not None:
                    progress(len(records), total)
    finally:
        env.close()
    return Evaluation(task, split, tuple(records), tuple(paths))


def save_evaluation(evaluation: Evaluation, out_dir: str | Path) -> Path:
    """Write ``episodes.csv``, ``summary.csv``, ``evaluation.yaml``, ``env.yaml``,
    ``paths.png`` and (with trained runs among the agents) ``curves.png`` to
    ``out_dir``; returns the folder."""
    from testbed.figures.agents import plot_paths, plot_seed_curves

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _write_rows(out / EPISODES_FILE, EpisodeRecord, evaluation.records)
    _write_rows(out / SUMMARY_FILE, AgentSummary, evaluation.summaries())
    labels = list(dict.fromkeys(r.agent for r in evaluation.records))
    spec = {
        "task": evaluation.task.name,
        "split": evaluation.split,
        "agents": labels,
        "runs": {a: sorted({r.run for r in evaluation.records if r.agent == a}) for a in labels},
        "episodes": len({r.episode for r in evaluation.records}),
    }
    (out / "evaluation.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    write_spec(evaluation.task.config(evaluation.split), out / ENV_FILE)
    paths = {a: [] for a in labels}
    for record, xy in zip(evaluation.records, evaluation.paths, strict=True):
        paths[record.agent].append(xy)
    env = make_env(evaluation.task, evaluation.split)
    try:
        nav = env.unwrapped
        cost = task_cost_layer(evaluation.task).values
        plot_paths(nav.world, nav.grid, cost, paths, out / PATHS_FILE)
    finally:
        env.close()
    trained = {a: [Path(u) for u in runs if u] for a, runs in spec["runs"].items()}
    curves = {}
    for label, runs in trained.items():
        if runs:
            try:
                curves[label] = seed_curves([trained_run_dir(u) for u in runs], _steps(runs))
            except InputError:  # no run of this agent ended a training episode
                continue
    if curves:
        plot_seed_curves(curves, CURVE_WINDOW, out / CURVES_FILE)
    return out


def _steps(runs: Sequence[Path]) -> float | None:
    """The training steps of the evaluated checkpoints (``model_<steps>_steps.zip``);
    ``None`` for final models."""
    steps = [int(u.stem.split("_")[1]) for u in runs if u.stem.startswith("model_")]
    return float(min(steps)) if steps else None


def _write_rows(path: Path, cls: type, rows: Sequence[object]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=[x.name for x in fields(cls)])
        writer.writeheader()
        writer.writerows(asdict(r) for r in rows)


def format_summary(summary: AgentSummary) -> dict[str, str]:
    """A summary's cells as shown in tables."""
    return {
        "agent": summary.agent,
        "episodes": str(summary.episodes),
        "return": f"{summary.return_mean:.2f}",
        "success": f"{summary.success_rate:.0%}" + _spread(summary, summary.success_std * 100),
        "collisions": str(summary.collisions),
        "episode cost": f"{summary.episode_cost_mean:.2f}"
        + _spread(summary, summary.episode_cost_std, ".1f"),
        "APE rmse (m)": f"{summary.ape_rmse_m:.3f}" + _spread(summary, summary.ape_rmse_std, ".3f"),
        "path (m)": f"{summary.path_length_m:.1f}",
    }


def _spread(summary: AgentSummary, std: float, spec: str = ".0f") -> str:
    """`` +- std`` over runs when the agent has several, else nothing."""
    return f" ± {std:{spec}}" if summary.runs > 1 else ""
