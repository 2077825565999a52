"""Agent training throughput on the corridor task against the raw simulator loop.

One process, one run, so the ratios hold under other load. The baseline is the bare
``Simulator.step`` + ``Simulator.scan`` loop on the task's world (what every env step must
do anyway); then env steps/s of the task env (its time limit and cost layer included) with
random actions, with ground truth and with MCL in the loop; then env steps/s *during PPO
training* (rollouts and updates together, Stable-Baselines3) with one env, and with two
workers vectorised sync (``DummyVecEnv``, one process) and async (``SubprocVecEnv``, a
process per env). Each loop runs ``REPEATS`` times and the best run counts. Needs the
``rl`` extra; run with ``make bench``.
"""

import importlib.util
import sys
import tempfile
from pathlib import Path

from bench_env import random_actions
from rich.console import Console
from rich.table import Table
from timing import best_seconds

from testbed.gym.tasks import get_task, make_env
from testbed.sim.simulator import Simulator
from worlds.catalog import resolve_world

TASK = "corridor"
STEPS = 1000
# PPO runs: rollouts of ROLLOUT steps per env, TRAIN_STEPS in all (updates included).
ROLLOUT = 256
TRAIN_STEPS = 1024
REPEATS = 2
SEED = 0


def raw_simulator(actions, config):
    """Steps/s of the bare simulator loop: one step and one scan per command."""
    world = resolve_world(config.world)
    spawn = world.bounds[0] + 2.0, (world.bounds[1] + world.bounds[3]) / 2.0, 0.0
    with Simulator(world, config.lidar, config.robot, config.odometry, seed=SEED) as sim:
        sim.reset(spawn)

        def run():
            for v, w in actions.tolist():
                step = sim.step(v * config.max_speed_mps, w * config.max_turn_radps, config.dt_s)
                sim.scan()
                if step.collided:
                    sim.reset(spawn)

        return len(actions) / best_seconds(run, REPEATS)


def task_env(actions, split):
    """Steps/s of the task env for ``split`` (ground truth: train, MCL: eval), resets included."""
    env = make_env(get_task(TASK), split)
    env.reset(seed=SEED)

    def run():
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()

    rate = len(actions) / best_seconds(run, REPEATS)
    env.close()
    return rate


def training(n_envs, vectorisation):
    """Env steps/s while PPO trains (all envs together; rollouts and updates included)."""
    from testbed.gym.agents.config import TrainConfig
    from testbed.gym.agents.ppo import make_model

    config = TrainConfig(
        task=TASK,
        n_envs=n_envs,
        vectorisation=vectorisation,
        n_steps=ROLLOUT,
        batch_size=64,
        seed=SEED,
    )
    with tempfile.TemporaryDirectory() as folder:
        model = make_model(config, Path(folder))
        rate = TRAIN_STEPS / best_seconds(lambda: model.learn(TRAIN_STEPS), REPEATS)
        model.get_env().close()
    return rate


def main():
    if importlib.util.find_spec("stable_baselines3") is None:
        print("bench_agents: skipped, Stable-Baselines3 (the rl extra) is not installed")
        return
    # Stable-Baselines3's save and system info take a ``gym`` folder on the path for OpenAI
    # Gym; nothing here needs it.
    sys.modules.setdefault("gym", None)
    task = get_task(TASK)
    config = task.config("train")
    actions = random_actions(STEPS, SEED)
    task_env(actions[:50], "eval")  # load the numba kernels' caches outside the timing
    baseline = raw_simulator(actions, config)
    rows = [
        ("raw Simulator.step + scan loop (baseline)", baseline),
        ("task env, ground truth, random actions", task_env(actions, "train")),
        ("task env, MCL in the loop, random actions", task_env(actions, "eval")),
        ("PPO training, 1 env, ground truth", training(1, "sync")),
        ("PPO training, 2 envs sync (DummyVecEnv, total)", training(2, "sync")),
        ("PPO training, 2 envs async (SubprocVecEnv, total)", training(2, "async")),
    ]
    table = Table(
        title=f"{TASK} task: {config.lidar.beams} beams, dt {config.dt_s} s; "
        f"PPO rollouts of {ROLLOUT} steps per env, {TRAIN_STEPS} steps per run"
    )
    table.add_column("loop")
    table.add_column("env steps/s", justify="right")
    table.add_column("vs baseline", justify="right")
    for name, rate in rows:
        table.add_row(name, f"{rate:.0f}", f"{rate / baseline:.2f}x")
    Console(width=120).print(table)


if __name__ == "__main__":
    main()
