"""Gymnasium environment throughput against the raw simulator loop it wraps.

Same world, lidar and random commands, one process. The baseline is the bare
``Simulator.step`` + ``Simulator.scan`` loop (what every env step must do anyway); the
env is measured through ``gymnasium.make`` (its wrappers included) with ground-truth
localisation, with MCL in the loop (500 particles), and as 2 async workers
(``gymnasium.make_vec``, total env steps per second). Episode resets are included where
episodes end; each loop runs ``REPEATS`` times and the best run counts. Run with ``make bench``.
"""

import gymnasium as gym
import numpy as np
from rich.console import Console
from rich.table import Table
from timing import best_seconds

import testbed  # noqa: F401  (registers the environment ids)
from testbed.gym.config import NavEnvConfig
from testbed.sim.simulator import Simulator
from worlds.catalog import resolve_world

ENV_ID = "testbed/Warehouse-v0"
WORLD = "warehouse"
STEPS = 1000
# Each loop runs this often; the best run counts (the least disturbed by other load).
REPEATS = 3
PARTICLES = 500
SEED = 0


def random_actions(n, seed):
    """``(n, 2)`` actions: forward half speed on average, any turn rate."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
    actions[:, 0] = np.abs(actions[:, 0])
    return actions


def raw_simulator(actions, config):
    """Steps/s of the bare simulator loop: one step and one scan per command."""
    world = resolve_world(WORLD)
    with Simulator(world, config.lidar, config.robot, config.odometry, seed=SEED) as sim:
        start = world.route_poses()[0]
        sim.reset(start)

        def run():
            for v, w in actions.tolist():
                step = sim.step(v * config.max_speed_mps, w * config.max_turn_radps, config.dt_s)
                sim.scan()
                if step.collided:
                    sim.reset(start)

        return len(actions) / best_seconds(run, REPEATS)


def single_env(actions, **kwargs):
    """Steps/s of one env made by ``gymnasium.make`` (wrappers included), resets included."""
    env = gym.make(ENV_ID, **kwargs)
    env.reset(seed=SEED)

    def run():
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()

    rate = len(actions) / best_seconds(run, REPEATS)
    env.close()
    return rate


def async_envs(actions, n_envs):
    """Total env steps/s of ``n_envs`` async workers (autoreset included)."""
    envs = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="async")
    envs.reset(seed=SEED)
    batch = np.repeat(actions[:, None, :], n_envs, axis=1)

    def run():
        for a in batch:
            envs.step(a)

    rate = n_envs * len(batch) / best_seconds(run, REPEATS)
    envs.close()
    return rate


def main():
    config = NavEnvConfig()
    actions = random_actions(STEPS, SEED)
    mcl = {"localisation": "mcl", "mcl": {"min_particles": PARTICLES, "max_particles": PARTICLES}}
    single_env(actions[:50], **mcl)  # load the numba kernels' caches outside the timing
    baseline = raw_simulator(actions, config)
    rows = [
        ("raw Simulator.step + scan loop (baseline)", baseline),
        ("env, ground truth", single_env(actions)),
        (f"env, MCL in the loop ({PARTICLES} particles)", single_env(actions, **mcl)),
        ("env, ground truth, 2 async workers (total)", async_envs(actions, 2)),
    ]
    table = Table(title=f"{ENV_ID}: {config.lidar.beams} beams, dt {config.dt_s} s, random actions")
    table.add_column("loop")
    table.add_column("steps/s", justify="right")
    table.add_column("vs baseline", justify="right")
    for name, rate in rows:
        table.add_row(name, f"{rate:.0f}", f"{rate / baseline:.2f}x")
    Console(width=120).print(table)


if __name__ == "__main__":
    main()
