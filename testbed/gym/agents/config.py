"""How an agent is trained: :class:`TrainConfig`, the ``agents`` spec section."""

from __future__ import annotations

from typing import Literal

from testbed.gym.tasks import get_task
from worlds.config import Count, NonNegativeFloat, NonNegativeInt, PositiveFloat, Probability, stage
from worlds.errors import InputError

# The trainable agents.
AGENT_KINDS = ("ppo", "ppo_lagrangian")
# A run's monitor logs are ``env<i>.monitor.csv``, one per training env; their columns
# beyond Stable-Baselines3's ``r, l, t`` come from the info of an episode's last step.
MONITOR_GLOB = "env*.monitor.csv"
MONITOR_KEYWORDS = ("episode_cost", "is_success")


@stage("agents")
class TrainConfig:
    """One training run of PPO or PPO-Lagrangian on a task.

    Args:
        task: A task of :data:`testbed.gym.tasks.TASKS`.
        agent: ``ppo`` or ``ppo_lagrangian``.
        steps: Env steps to train for (all envs together).
        seed: Seeds PPO and the envs.
        n_envs: Parallel training envs.
        vectorisation: ``sync`` (one process), ``async`` (one process per env) or
            ``blocks`` (``workers`` processes, this one included, each stepping a block
            of the envs over shared memory: :mod:`testbed.gym.vector`).
        learning_rate: Adam step size.
        n_steps: Steps per env per rollout.
        batch_size: Minibatch size.
        n_epochs: Passes over each rollout.
        gamma: Discount.
        ent_coef: Entropy bonus.
        net_arch: Hidden layers of the policy and value networks.
        checkpoint_every: Steps between checkpoints (all envs together).
        cost_budget: Episode-cost budget (``ppo_lagrangian``); ``None``: the task's.
        lagrange_lr: Step size of the multiplier's dual ascent (per unit of cost excess).
        lagrange_init: The multiplier's initial value.
        workers: Processes stepping the envs with ``vectorisation: blocks`` (at most
            ``n_envs``).
    """

    task: str = "corridor"
    agent: Literal["ppo", "ppo_lagrangian"] = "ppo"
    steps: Count = 60_000
    seed: NonNegativeInt = 0
    n_envs: Count = 1
    vectorisation: Literal["sync", "async", "blocks"] = "sync"
    learning_rate: PositiveFloat = 3e-4
    n_steps: Count = 512
    batch_size: Count = 64
    n_epochs: Count = 10
    gamma: Probability = 0.99
    ent_coef: NonNegativeFloat = 0.0
    net_arch: tuple[Count, ...] = (64, 64)
    checkpoint_every: Count = 10_000
    cost_budget: NonNegativeFloat | None = None
    lagrange_lr: PositiveFloat = 0.005
    lagrange_init: NonNegativeFloat = 0.0
    workers: Count = 2

    @property
    def budget(self) -> float:
        """The episode-cost budget in force: ``cost_budget`` or the task's."""
        return get_task(self.task).cost_budget if self.cost_budget is None else self.cost_budget


def require_sb3() -> None:
    """Fail with the install command when Stable-Baselines3 (the ``rl`` extra) is missing.

    Raises:
        InputError: It is not installed.
    """
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise InputError(
            "PPO needs Stable-Baselines3 (the rl extra)",
            field="agent",
            hint="pip install -c constraints.txt -e '.[rl]'",
        ) from None
