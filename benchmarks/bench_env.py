"""Gymnasium environment throughput against the raw simulator loop it wraps.

Same world, lidar and random commands, one process. The baseline is the bare
``Simulator.step`` + ``Simulator.scan`` loop (what every env step must do anyway); the
env is measured through ``gymnasium.make`` (its wrappers included) with ground-truth
localisation, with MCL in the loop (500 particles), with the grid and the lookup-table
lidar (``lidar.backend``), and as 2 async workers (``gymnasium.make_vec``, total env steps
per second) against one env of the same kind. Episode resets are included where episodes
end; each loop runs ``REPEATS`` times and the best run counts; single-process loops are
timed in CPU seconds (the machine is shared), async workers on the wall clock. Aims: the
ground-truth env with the grid lidar >= 5x the ground-truth env with the PyBullet lidar;
2 async workers >= 1.8x one env (which needs 2 free cores: the load average is printed
beside). Run with ``make bench``.
"""

import time

import gymnasium as gym
import numpy as np
from rich.console import Console
from rich.table import Table
from timing import best_seconds, cpu_clock, load_note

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

        return len(actions) / best_seconds(run, REPEATS, cpu_clock)


def single_env(actions, clock=cpu_clock, **kwargs):
    """Steps/s of one env made by ``gymnasium.make`` (wrappers included), resets included;
    per CPU second by default, per wall second with ``clock=time.perf_counter``."""
    env = gym.make(ENV_ID, **kwargs)
    env.reset(seed=SEED)

    def run():
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()

    rate = len(actions) / best_seconds(run, REPEATS, clock)
    env.close()
    return rate


def async_envs(actions, n_envs, **kwargs):
    """Total env steps/s of ``n_envs`` async workers (autoreset included)."""
    envs = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="async", **kwargs)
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
    grid = {"lidar": {"backend": "grid"}}
    table = {"lidar": {"backend": "table"}}
    for kwargs in (mcl, grid, table):  # load the numba kernels' caches and the table
        single_env(actions[:50], **kwargs)
    baseline = raw_simulator(actions, config)
    pybullet_env = single_env(actions)
    grid_env = single_env(actions, **grid)
    rows = [
        ("raw Simulator.step + scan loop (baseline)", baseline),
        ("env, ground truth", pybullet_env),
        (f"env, MCL in the loop ({PARTICLES} particles)", single_env(actions, **mcl)),
        ("env, ground truth, grid lidar", grid_env),
        ("env, ground truth, table lidar", single_env(actions, **table)),
    ]
    # Async workers run in other processes: wall clock, against one env on the wall clock.
    scaling = []
    for name, kwargs in (("", {}), (", grid lidar", grid)):
        one = single_env(actions, clock=time.perf_counter, **kwargs)
        two = async_envs(actions, 2, **kwargs)
        scaling.append((name, one, two))
    table_out = Table(
        title=f"{ENV_ID}: {config.lidar.beams} beams, dt {config.dt_s} s, random actions"
    )
    table_out.add_column("loop")
    table_out.add_column("steps/s", justify="right")
    table_out.add_column("vs baseline", justify="right")
    for name, rate in rows:
        table_out.add_row(name, f"{rate:.0f}", f"{rate / baseline:.2f}x")
    console = Console(width=120)
    console.print(table_out)
    wall = Table(title="async scaling, wall clock (needs 2 free cores)")
    for col in ("env, ground truth", "one env steps/s", "2 async workers steps/s (total)", "ratio"):
        wall.add_column(col, justify="left" if col.startswith("env") else "right")
    for name, one, two in scaling:
        wall.add_row(f"env{name}", f"{one:.0f}", f"{two:.0f}", f"{two / one:.2f}x")
    console.print(wall)
    console.print(
        f"ground-truth env: grid lidar {grid_env / pybullet_env:.2f}x the PyBullet lidar's "
        f"(aim 5x); ground truth vs raw loop {pybullet_env / baseline:.2f}x (aim 0.9x); "
        f"2 async workers vs one env: {scaling[0][2] / scaling[0][1]:.2f}x (PyBullet lidar), "
        f"{scaling[1][2] / scaling[1][1]:.2f}x (grid lidar) (aim 1.8x; {load_note()})"
    )


if __name__ == "__main__":
    main()
