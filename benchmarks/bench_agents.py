"""Agent training throughput on the corridor task against the raw simulator loop.

One process, one run, so the ratios hold under other load. The baseline is the bare
``Simulator.step`` + ``Simulator.scan`` loop on the task's world (what every env step must
do anyway); then env steps/s of the task env (its time limit and cost layer included) with
random actions, with ground truth and with MCL in the loop; then env steps/s *during PPO
training* (rollouts and updates together, Stable-Baselines3) with one env, and with two
workers vectorised sync (``DummyVecEnv``, one process) and async (``SubprocVecEnv``, a
process per env). Each loop runs ``REPEATS`` times and the best run counts. Last, PPO
training on ``PAIR_ENVS`` envs vectorised ``blocks`` (2 workers: this process and one
forked one, each stepping half the envs, :mod:`testbed.gym.vector`) against ``sync`` with
as many envs, timed in turns (``ROUNDS`` rounds, the median of per-round ratios), with
the CPU seconds of every process involved. Needs the ``rl`` extra; run with ``make bench``.
"""

import importlib.util
import sys
import tempfile
from pathlib import Path

from bench_env import random_actions, worker_cpu_seconds
from rich.console import Console
from rich.table import Table
from timing import best_seconds, cpu_clock, load_note, median_ratio, median_seconds, rounds_of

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
# Blocks against sync: envs, and rounds of one training run each.
PAIR_ENVS = 4
ROUNDS = 3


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


def blocks_against_sync():
    """PPO training on ``PAIR_ENVS`` envs, ``sync`` and ``blocks`` (2 workers) in turns:
    per candidate the median env steps/s over the rounds and the CPU seconds per 1000
    steps of this process and the workers; and the median per-round speed-up of blocks."""
    from testbed.gym.agents.config import TrainConfig
    from testbed.gym.agents.ppo import make_model

    kinds = ("sync", "blocks")
    cpu = dict.fromkeys(kinds, 0.0)
    with tempfile.TemporaryDirectory() as folder:
        models = {
            kind: make_model(
                TrainConfig(
                    task=TASK,
                    n_envs=PAIR_ENVS,
                    vectorisation=kind,
                    workers=2,
                    n_steps=TRAIN_STEPS // PAIR_ENVS,
                    batch_size=64,
                    seed=SEED,
                ),
                Path(folder) / kind,
            )
            for kind in kinds
        }
        pids = {"sync": [], "blocks": [p.pid for p in models["blocks"].get_env().envs._procs]}

        def learn(kind):
            def run():
                start = cpu_clock() + worker_cpu_seconds(pids[kind])
                models[kind].learn(TRAIN_STEPS)
                cpu[kind] += cpu_clock() + worker_cpu_seconds(pids[kind]) - start

            return run

        times = rounds_of([learn(kind) for kind in kinds], ROUNDS, 1)
        for model in models.values():
            model.get_env().close()
    rates = {k: TRAIN_STEPS / median_seconds(times, i) for i, k in enumerate(kinds)}
    cpu_per_1000 = {k: 1000 * cpu[k] / (ROUNDS * TRAIN_STEPS) for k in kinds}
    return rates, cpu_per_1000, median_ratio(times, 0, 1)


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
    rates, cpu, speedup = blocks_against_sync()
    for kind, label in (("sync", "DummyVecEnv"), ("blocks", "2 workers, NavigationVectorEnv")):
        name = f"PPO training, {PAIR_ENVS} envs {kind} ({label}, total)"
        table.add_row(name, f"{rates[kind]:.0f}", f"{rates[kind] / baseline:.2f}x")
    console = Console(width=120)
    console.print(table)
    console.print(
        f"PPO training, {PAIR_ENVS} envs, blocks (2 workers) vs sync: {speedup:.2f}x env "
        f"steps/s (wall, median of {ROUNDS} rounds in turns); CPU s per 1000 steps, all "
        f"processes: sync {cpu['sync']:.2f}, blocks {cpu['blocks']:.2f}; {load_note()}"
    )


if __name__ == "__main__":
    main()
