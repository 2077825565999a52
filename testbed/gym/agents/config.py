"""How an agent is trained: :class:`TrainConfig`, the ``agents`` spec section."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from testbed.gym.tasks import get_task
from worlds.config import Count, NonNegativeFloat, NonNegativeInt, PositiveFloat, Probability, stage
from worlds.errors import InputError

# The trainable agents.
AGENT_KINDS = ("ppo", "ppo_lagrangian", "ppo_pid_lagrangian")
# The agents trained on a penalised reward with a multiplier.
CONSTRAINED_KINDS = ("ppo_lagrangian", "ppo_pid_lagrangian")
# A run's monitor logs are ``env<i>.monitor.csv``, one per training env; their columns
# beyond Stable-Baselines3's ``r, l, t`` come from the info of an episode's last step.
MONITOR_GLOB = "env*.monitor.csv"
MONITOR_KEYWORDS = ("episode_cost", "is_success")
# A run's checkpoints, ``model_<steps>_steps.zip``, are in this folder of the run's.
CHECKPOINT_DIR = "checkpoints"


@stage("agents")
class TrainConfig:
    """One training run of PPO, PPO-Lagrangian or PPO-PID-Lagrangian on a task.

    The constrained agents train on ``(r - lam * c) / (1 + lam)``
    (:mod:`testbed.gym.agents.multiplier`). ``ppo_lagrangian`` moves ``lam`` by dual
    ascent on the mean *episode* cost against ``cost_budget``; ``ppo_pid_lagrangian``
    by the PID Lagrangian on the mean episode cost *per step of the time limit* (episode
    cost / ``max_episode_steps``, as Safety-Gymnasium's budget of 25 per 1000 steps is
    0.025) against ``step_cost_budget``: one budget for tasks of any episode length.
    Its gains are per unit of that rate.

    Args:
        task: A task of :data:`testbed.gym.tasks.TASKS`.
        agent: ``ppo``, ``ppo_lagrangian`` or ``ppo_pid_lagrangian``.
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
        step_cost_budget: ``ppo_pid_lagrangian``'s budget on the episode cost per step
            of the task's time limit.
        budget_anneal_steps: ``ppo_pid_lagrangian``'s budget falls linearly from the
            measured cost of its first rollout to ``step_cost_budget`` over these
            training steps (a curriculum; 0: the budget from the start).
        pid_kp: Proportional gain of the PID multiplier.
        pid_ki: Integral gain.
        pid_kd: Derivative gain.
        pid_d_delay: Updates the derivative looks back.
        pid_ema: Smoothing of the proportional error and of the derivative's cost.
        lagrange_max: Cap of the PID multiplier.
        workers: Processes stepping the envs with ``vectorisation: blocks`` (at most
            ``n_envs``).
    """

    task: str = "corridor"
    agent: Literal["ppo", "ppo_lagrangian", "ppo_pid_lagrangian"] = "ppo"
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
    step_cost_budget: Probability = 0.06
    budget_anneal_steps: NonNegativeInt = 0
    pid_kp: NonNegativeFloat = 1.0
    pid_ki: NonNegativeFloat = 0.05
    pid_kd: NonNegativeFloat = 1.0
    pid_d_delay: Count = 10
    pid_ema: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.9
    lagrange_max: PositiveFloat = 0.15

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
