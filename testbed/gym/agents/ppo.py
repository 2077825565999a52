"""PPO and cost-constrained PPO (PPO-Lagrangian) on a task, with Stable-Baselines3.

:func:`train` trains Stable-Baselines3's PPO (Schulman et al. 2017) on a task's training
env (ground-truth localisation), seeded, with checkpoints, a monitor log per env
(``env<i>.monitor.csv``: each episode's return, length, cost and success) and the
resolved :class:`TrainConfig` written as ``config.yaml`` beside ``model.zip``, and
Stable-Baselines3's own training statistics per rollout (losses, entropy, KL, explained
variance) in ``progress.csv`` there too (its default would make an empty folder in the
system's temporary directory for every run).

The cost-constrained agent (``agent="ppo_lagrangian"``) is PPO on the Lagrangian of the
constrained problem ``max E[return] s.t. E[episode cost] <= budget`` (Ray, Achiam and
Amodei 2019, *Benchmarking Safe Exploration in Deep RL*, PPO-Lagrangian): every step's
reward becomes ``(r - lam * c) / (1 + lam)`` (:class:`LagrangianPenalty`; the division
keeps the reward's scale as ``lam`` grows), and after every rollout the multiplier takes
a projected gradient step on the dual, ``lam <- max(0, lam + lr * (mean episode cost -
budget))``, over the episodes the rollout finished (:class:`LagrangeMultiplier`).
``agent="ppo_pid_lagrangian"`` trains on the same reward with the multiplier set by the
PID Lagrangian (Stooke, Achiam and Abbeel 2020) on the episode cost per step of the time
limit, optionally against a budget annealed from the first rollout's cost
(:mod:`testbed.gym.agents.multiplier`). The multipliers are logged to ``lagrange.csv``,
a row per update.

Stable-Baselines3 is the optional ``rl`` extra (``pip install -e '.[rl]'``): this module
imports it, so import this module only after
:func:`~testbed.gym.agents.config.require_sb3`; the rest of the package works without it.
Vectorisation (``TrainConfig.vectorisation``): ``sync`` steps the envs in this process
(``DummyVecEnv``), ``async`` in a process per env (``SubprocVecEnv``), ``blocks`` in
``workers`` processes, this one included, each a block of envs over shared memory
(:class:`~testbed.gym.agents.block_vec_env.BlockVecEnv` over
:class:`~testbed.gym.vector.NavigationVectorEnv`), each env in the same wrappers as
``sync``'s, built in the process that steps it.

Determinism: torch on one thread, ``seed`` seeding PPO (torch, numpy, the action sampler)
and the envs (``seed + i``): a seed reproduces a run bit for bit, and ``blocks`` gives the
run ``sync`` gives with as many envs, whatever ``workers`` (the same steps of the same
envs in the same wrappers; ``tests/gym/agents/test_block_vec_env.py``).
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from testbed.experiments.results import write_spec
from testbed.gym.agents.block_vec_env import BlockVecEnv
from testbed.gym.agents.config import (
    CHECKPOINT_DIR,
    CONSTRAINED_KINDS,
    MONITOR_KEYWORDS,
    TrainConfig,
)
from testbed.gym.agents.curves import trained_run_dir
from testbed.gym.agents.multiplier import AnnealedBudget, DualAscent, PIDLagrangian
from testbed.gym.tasks import env_arguments, get_task, make_env
from testbed.gym.vector import NavigationVectorEnv
from worlds.errors import InputError

MODEL_FILE = "model.zip"
CONFIG_FILE = "config.yaml"
LAGRANGE_FILE = "lagrange.csv"
LAGRANGE_COLUMNS = (
    "timesteps",
    "episodes",
    "mean_episode_cost",
    "measured_cost",
    "budget",
    "multiplier",
)

# ``progress(done_steps, total_steps)``.
Progress = Callable[[int, int], None]


class EpisodeCost(gym.Wrapper):
    """Adds ``info["episode_cost"]``, the sum of ``info["cost"]``, on an episode's last step."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self._cost = 0.0

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._cost = 0.0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._cost += float(info["cost"])
        if terminated or truncated:
            info["episode_cost"] = self._cost
        return obs, reward, terminated, truncated, info


class LagrangianPenalty(gym.Wrapper):
    """Reward ``(r - multiplier * info["cost"]) / (1 + multiplier)``; the multiplier is set
    from outside (by :class:`LagrangeMultiplier`, through the vector env's ``set_attr``)."""

    def __init__(self, env: gym.Env, multiplier: float = 0.0) -> None:
        super().__init__(env)
        self.multiplier = float(multiplier)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        lam = self.multiplier
        return (
            obs,
            (float(reward) - lam * float(info["cost"])) / (1.0 + lam),
            terminated,
            truncated,
            info,
        )


@dataclass(frozen=True)
class TrainResult:
    """A training run: the trained model, where it was written, the multiplier history
    (the constrained agents; empty for ``ppo``)."""

    model: PPO
    out_dir: Path
    model_path: Path
    steps: int
    multipliers: tuple[float, ...]


def _training_wrappers(
    env: gym.Env, index: int, lagrangian: bool, out_dir: str, multiplier: float
) -> gym.Env:
    """Training env ``index`` in its wrappers: episode cost, monitor log, penalty."""
    env = EpisodeCost(env)
    env = Monitor(env, str(Path(out_dir) / f"env{index}"), info_keywords=MONITOR_KEYWORDS)
    return LagrangianPenalty(env, multiplier) if lagrangian else env


def _training_env(task_name: str, index: int, **wrappers: Any) -> gym.Env:
    """Training env ``index``: the task env in its wrappers (a picklable factory)."""
    return _training_wrappers(make_env(get_task(task_name), "train"), index, **wrappers)


def _training_vec_env(config: TrainConfig, out_dir: Path) -> VecEnv:
    """The ``config.n_envs`` training envs, vectorised as ``config.vectorisation`` says."""
    wrappers = {
        "lagrangian": config.agent in CONSTRAINED_KINDS,
        "out_dir": str(out_dir),
        "multiplier": config.lagrange_init,
    }
    if config.vectorisation == "blocks":
        task = get_task(config.task)
        envs = NavigationVectorEnv(
            config.n_envs,
            workers=config.workers,
            max_episode_steps=task.max_episode_steps,
            autoreset_mode=AutoresetMode.SAME_STEP,
            wrap=partial(_training_wrappers, **wrappers),
            **env_arguments(task, "train"),
        )
        return BlockVecEnv(envs)
    factories = [partial(_training_env, config.task, i, **wrappers) for i in range(config.n_envs)]
    return DummyVecEnv(factories) if config.vectorisation == "sync" else SubprocVecEnv(factories)


def make_model(config: TrainConfig, out_dir: Path) -> PPO:
    """The untrained PPO model over ``config.n_envs`` training envs logging to ``out_dir``."""
    torch.set_num_threads(1)
    vec = _training_vec_env(config, out_dir)
    arch = list(config.net_arch)
    return PPO(
        "MlpPolicy",
        vec,
        learning_rate=config.learning_rate,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        gamma=config.gamma,
        ent_coef=config.ent_coef,
        policy_kwargs={"net_arch": {"pi": arch, "vf": arch}},
        seed=config.seed,
        device="cpu",
    )


def train(
    config: TrainConfig, out_dir: str | Path, progress: Progress | None = None
) -> TrainResult:
    """Train PPO or PPO-Lagrangian; write model, checkpoints, logs and spec to ``out_dir``.

    Args:
        config: The run.
        out_dir: Folder to write into (created; its files overwritten).
        progress: Called as ``progress(done_steps, total_steps)`` after every step.

    Raises:
        InputError: An unknown task, a batch larger than a rollout, or more block workers
            than envs.
    """
    get_task(config.task)
    if config.batch_size > config.n_steps * config.n_envs:
        raise InputError(
            f"a batch of {config.batch_size} exceeds a rollout of "
            f"{config.n_steps * config.n_envs} steps",
            field="agents.batch_size",
            hint="lower batch_size or raise n_steps",
        )
    if config.vectorisation == "blocks" and config.workers > config.n_envs:
        raise InputError(
            f"{config.workers} workers need at least as many envs, got n_envs {config.n_envs}",
            field="agents.workers",
            hint="lower workers or raise n_envs",
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_spec(config, out / CONFIG_FILE)
    model = make_model(config, out)
    logger = configure(str(out), ["csv"])
    model.set_logger(logger)

    callbacks: list[BaseCallback] = [
        ProgressCallback(config.steps, progress),
        CheckpointCallback(
            max(config.checkpoint_every // config.n_envs, 1),
            str(out / CHECKPOINT_DIR),
            name_prefix="model",
        ),
    ]
    lagrange = None
    if config.agent in CONSTRAINED_KINDS:
        lagrange = multiplier_callback(config, out / LAGRANGE_FILE)
        callbacks.append(lagrange)
    model_path = out / MODEL_FILE
    try:
        model.learn(total_timesteps=config.steps, callback=CallbackList(callbacks))
        model.save(model_path)
    finally:
        logger.close()  # progress.csv's file
        model.get_env().close()  # the monitor logs, the workers (also when learning failed)
    history = () if lagrange is None else tuple(lagrange.history)
    return TrainResult(model, out, model_path, int(model.num_timesteps), history)


class ProgressCallback(BaseCallback):
    """Reports ``progress(done_steps, total_steps)`` after every step."""

    def __init__(self, total: int, progress: Progress | None) -> None:
        super().__init__()
        self._total, self._progress = total, progress

    def _on_step(self) -> bool:
        if self._progress is not None:
            self._progress(self.num_timesteps, self._total)
        return True


class LagrangeMultiplier(BaseCallback):
    """Updates the Lagrange multiplier after every rollout from the episodes it finished.

    Args:
        law: The update law (:class:`DualAscent` or :class:`PIDLagrangian`).
        budget: The budget, in the units of the measured cost.
        horizon: The measured cost is the mean episode cost over ``horizon`` (1: the
            episode cost; the task's time limit: cost per step of the horizon).
        log_path: CSV of ``timesteps, episodes, mean_episode_cost, measured_cost,
            budget, multiplier``, a row appended at every update.

    Attributes:
        history: The multiplier after every update.
    """

    def __init__(
        self,
        law: DualAscent | PIDLagrangian,
        budget: AnnealedBudget,
        horizon: float,
        log_path: Path,
    ) -> None:
        super().__init__()
        self.law, self.budget, self.horizon, self.log_path = law, budget, horizon, log_path
        self.history: list[float] = []
        self._costs: list[float] = []

    @property
    def multiplier(self) -> float:
        """The multiplier in force."""
        return self.law.multiplier

    def _on_step(self) -> bool:
        self._costs += [i["episode_cost"] for i in self.locals["infos"] if "episode_cost" in i]
        return True

    def _on_rollout_end(self) -> None:
        # A rollout that finished no episode leaves the multiplier as it is.
        if not self._costs:
            return
        episode_cost = float(np.mean(self._costs))
        measured = episode_cost / self.horizon
        budget = self.budget.at(self.num_timesteps, measured)
        multiplier = self.law.update(measured, budget)
        self.training_env.set_attr("multiplier", multiplier)
        self.history.append(multiplier)
        row = (self.num_timesteps, len(self._costs), episode_cost, measured, budget, multiplier)
        with self.log_path.open("a", newline="") as f:
            csv.writer(f).writerow(row)
        self._costs = []

    def _on_training_start(self) -> None:
        with self.log_path.open("w", newline="") as f:
            csv.writer(f).writerow(LAGRANGE_COLUMNS)


def multiplier_callback(config: TrainConfig, log_path: Path) -> LagrangeMultiplier:
    """The multiplier of a constrained agent's run, as its config says."""
    if config.agent == "ppo_lagrangian":
        law: DualAscent | PIDLagrangian = DualAscent(config.lagrange_lr, config.lagrange_init)
        return LagrangeMultiplier(law, AnnealedBudget(config.budget), 1.0, log_path)
    law = PIDLagrangian(
        kp=config.pid_kp,
        ki=config.pid_ki,
        kd=config.pid_kd,
        d_delay=config.pid_d_delay,
        p_ema=config.pid_ema,
        d_ema=config.pid_ema,
        initial=config.lagrange_init,
        maximum=config.lagrange_max,
    )
    budget = AnnealedBudget(config.step_cost_budget, config.budget_anneal_steps)
    horizon = float(get_task(config.task).max_episode_steps)
    return LagrangeMultiplier(law, budget, horizon, log_path)


class PPOAgent:
    """A trained PPO policy acting deterministically (the mean action).

    Args:
        model_path: A run folder, its ``model.zip`` or a checkpoint, written by
            :func:`train`.
        name: Label; the run folder's name by default.

    Attributes:
        run: The model file.
    """

    done = False

    def __init__(self, model_path: str | Path, name: str | None = None) -> None:
        path = Path(model_path)
        if path.is_dir():
            path = path / MODEL_FILE
        if not path.is_file():
            raise InputError(
                f"no trained model at {path}",
                field="run",
                hint="give a folder written by 'testbed agents train' or its model.zip",
            )
        self.model = PPO.load(path, device="cpu")
        self.name = name or trained_run_dir(path).name
        self.run = str(path)

    @classmethod
    def from_model(cls, model: PPO, name: str) -> PPOAgent:
        """An agent acting with a model in memory (e.g. :attr:`TrainResult.model`)."""
        agent = cls.__new__(cls)
        agent.model, agent.name, agent.run = model, name, ""
        return agent

    def reset(
        self, env: gym.Env, obs: NDArray[np.float32], info: dict[str, Any], seed: int
    ) -> None:
        """PPO keeps no state between steps."""

    def act(self, obs: NDArray[np.float32], info: dict[str, Any]) -> NDArray[np.float32]:
        action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action, np.float32)
