"""Gymnasium environment throughput: against today's env, the raw simulator loop, and vectorised.

Same world, lidar and random commands. Baselines, each measured in this run:

- **today's env**: the ground-truth env as it was when issue 18 was filed, on the
  simulator as it was then, with today's default PyBullet lidar
  (``reference_env.TodayNavigationEnv``, through ``gymnasium.make`` with the registered
  env's wrappers); beside it the same env code on this simulator
  (``reference_env.TodayEnvCode``, the baseline before the simulator's step got lean);
- **the raw simulator loop**: the bare ``Simulator.step`` + ``Simulator.scan`` loop (what
  every env step must do anyway), on the same lidar as the env it is compared with.

Envs go through ``gymnasium.make`` (wrappers included) with ground-truth localisation,
with MCL in the loop (500 particles), with the grid and the lookup-table lidar
(``lidar.backend``) and with a cost layer. Vector envs (total env steps per second) are
``gymnasium.make_vec``'s async workers and :class:`~testbed.gym.vector.NavigationVectorEnv`
(blocks of envs per worker process over shared memory, or all in this process), with lean
infos, against one env of the same kind. Episode resets are included where episodes
end; each loop runs ``REPEATS`` times and the best run counts; single-process loops are
timed in CPU seconds (the machine is shared), vector envs on the wall clock (they need 2
free cores: the load average is printed beside). The last lines give one acceptance item
each, with its target. Run with ``make bench``.
"""

import time

import gymnasium as gym
import numpy as np
from reference_env import TODAY_ENV_CODE_ID, TODAY_ENV_ID
from rich.console import Console
from rich.table import Table
from timing import best_seconds, cpu_clock, load_note, median_ratio, median_seconds, rounds_of

import testbed  # noqa: F401  (registers the environment ids)
from testbed.gym.config import NavEnvConfig
from testbed.gym.spawn import world_assets
from testbed.sim.simulator import Simulator
from worlds.catalog import resolve_world
from worlds.config import from_mapping

ENV_ID = "testbed/Warehouse-v0"
WORLD = "warehouse"
STEPS = 1000
# Each loop runs this often; the best run counts (the least disturbed by other load).
REPEATS = 3
# Rounds of the side-by-side loops behind the acceptance ratios.
ROUNDS = 3
PARTICLES = 500
SEED = 0
# Envs per worker in the blocked vector env's second configuration.
BLOCK = 4
AIM_GRID_VS_TODAY = 5.0
AIM_ENV_VS_RAW = 0.9
AIM_TWO_WORKERS = 1.8


def random_actions(n, seed):
    """``(n, 2)`` actions: forward half speed on average, any turn rate."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
    actions[:, 0] = np.abs(actions[:, 0])
    return actions


def episodes(actions, **kwargs):
    """The episodes one env drives under ``actions`` from ``reset(seed=SEED)``:
    ``(starts, resets)``, the true start pose of each episode and the indices of the
    steps after which the env was reset."""
    env = gym.make(ENV_ID, **kwargs)
    _, info = env.reset(seed=SEED)
    starts, resets = [info["pose_true"]], []
    for k, a in enumerate(actions):
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            _, info = env.reset()
            starts.append(info["pose_true"])
            resets.append(k)
    env.close()
    return starts, resets


def raw_runner(actions, **kwargs):
    """The bare simulator loop, one step and one scan per command, driving the episodes
    of the env made with ``kwargs`` (same starts, same resets: the same poses and scans).

    Returns:
        ``(run, close)``: one pass over ``actions``, and the simulator's release.
    """
    config = from_mapping(NavEnvConfig, {k: v for k, v in kwargs.items() if k != "cost_layer"})
    starts, resets = episodes(actions, **kwargs)
    commands = (actions * [config.max_speed_mps, config.max_turn_radps]).tolist()
    sim = Simulator(resolve_world(WORLD), config.lidar, config.robot, config.odometry)

    def run():
        sim.reset(starts[0])
        sim.scan()
        episode = 1
        for k, (v, w) in enumerate(commands):
            sim.step(v, w, config.dt_s)
            sim.scan()
            if episode < len(starts) and resets[episode - 1] == k:
                sim.reset(starts[episode])
                sim.scan()
                episode += 1

    return run, sim.close


def env_runner(actions, env_id=ENV_ID, **kwargs):
    """One env made by ``gymnasium.make`` (wrappers included) driven from
    ``reset(seed=SEED)`` by ``actions``, reset where its episodes end.

    Returns:
        ``(run, close)``: one pass over ``actions``, and the env's release.
    """
    env = gym.make(env_id, **kwargs)

    def run():
        env.reset(seed=SEED)
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()

    return run, env.close


def observations(actions, env_id=ENV_ID, **kwargs):
    """Every observation one env gives under ``actions`` (see :func:`env_runner`)."""
    env = gym.make(env_id, **kwargs)
    out = [env.reset(seed=SEED)[0]]
    for a in actions:
        obs, _, terminated, truncated, _ = env.step(a)
        out.append(obs)
        if terminated or truncated:
            out.append(env.reset()[0])
    env.close()
    return np.array(out)


def check_baselines(actions):
    """Today's envs must give this env's numbers: only their time may differ."""
    ours = observations(actions)
    for env_id in (TODAY_ENV_ID, TODAY_ENV_CODE_ID):
        if not np.array_equal(observations(actions, env_id), ours):
            raise RuntimeError(f"{env_id} does not reproduce {ENV_ID}'s observations")


def single_env(actions, clock=cpu_clock, env_id=ENV_ID, **kwargs):
    """Steps/s of one env (see :func:`env_runner`), per CPU second by default, per wall
    second with ``clock=time.perf_counter``."""
    run, close = env_runner(actions, env_id, **kwargs)
    rate = len(actions) / best_seconds(run, REPEATS, clock)
    close()
    return rate


def vector_envs(actions, n_envs, **kwargs):
    """Total env steps/s (wall clock) of a ``gymnasium.make_vec`` vector env (autoreset)."""
    envs = gym.make_vec(ENV_ID, num_envs=n_envs, **kwargs)
    envs.reset(seed=SEED)
    batch = np.repeat(actions[:, None, :], n_envs, axis=1)

    def run():
        for a in batch:
            envs.step(a)

    rate = n_envs * len(batch) / best_seconds(run, REPEATS)
    envs.close()
    return rate


def cost_layer():
    """A cost layer on the warehouse's grid (a gradient), as the agents' tasks give one."""
    grid = world_assets(WORLD, NavEnvConfig().grid_resolution_m, 0.5).grid
    return np.linspace(0.0, 1.0, grid.shape[1])[None, :].repeat(grid.shape[0], axis=0)


def main():
    config = NavEnvConfig()
    actions = random_actions(STEPS, SEED)
    mcl = {"localisation": "mcl", "mcl": {"min_particles": PARTICLES, "max_particles": PARTICLES}}
    grid = {"lidar": {"backend": "grid"}}
    table = {"lidar": {"backend": "table"}}
    layer = {"cost": "layer", "cost_layer": cost_layer()}
    for kwargs in (mcl, grid, table):  # load the numba kernels' caches and the table
        single_env(actions[:50], **kwargs)
    check_baselines(actions)
    # The loops the acceptance ratios compare run side by side, round after round, so a
    # drift of the machine's load favours none of them (medians of per-round ratios).
    loops = [
        ("today's env: ground truth, PyBullet lidar (baseline)", env_runner(actions, TODAY_ENV_ID)),
        ("today's env code on this simulator", env_runner(actions, TODAY_ENV_CODE_ID)),
        ("raw Simulator.step + scan loop, PyBullet lidar", raw_runner(actions)),
        ("env, ground truth", env_runner(actions)),
        ("raw Simulator.step + scan loop, grid lidar", raw_runner(actions, **grid)),
        ("env, ground truth, grid lidar", env_runner(actions, **grid)),
    ]
    times = rounds_of([run for _, (run, _) in loops], ROUNDS, REPEATS, cpu_clock)
    for _, (_, close) in loops:
        close()
    rows = [(name, STEPS / median_seconds(times, i)) for i, (name, _) in enumerate(loops)]
    rows += [
        (f"env, MCL in the loop ({PARTICLES} particles)", single_env(actions, **mcl)),
        ("env, ground truth, table lidar", single_env(actions, **table)),
        ("today's env with a cost layer", single_env(actions, env_id=TODAY_ENV_ID, **layer)),
        ("env, ground truth, cost layer", single_env(actions, **layer)),
    ]
    today = rows[0][1]
    console = Console(width=120)
    cpu = Table(
        title=f"{ENV_ID}: {config.lidar.beams} beams, dt {config.dt_s} s, random actions "
        "(steps per CPU second)"
    )
    for col in ("loop", "steps/s", "vs today's env"):
        cpu.add_column(col, justify="left" if col == "loop" else "right")
    for name, rate in rows:
        cpu.add_row(name, f"{rate:.0f}", f"{rate / today:.2f}x")
    console.print(cpu)

    # Vector envs run in other processes: wall clock, against one env on the wall clock.
    lean = {"info": "lean"}
    wall = Table(title=f"vector envs, lean infos, wall clock ({load_note()} at the start)")
    for col in ("lidar", "vector env", "envs", "total steps/s", "vs one env"):
        wall.add_column(col, justify="left" if col in ("lidar", "vector env") else "right")
    scaling = {}
    for lidar_name, kwargs in (("PyBullet", lean), ("grid", {**lean, **grid})):
        one = single_env(actions, clock=time.perf_counter, **kwargs)
        ours = {"vectorization_mode": "vector_entry_point", **kwargs}
        candidates = [
            ("one env (baseline)", 1, one),
            (
                "gymnasium async, 2 workers",
                2,
                vector_envs(actions, 2, vectorization_mode="async", **kwargs),
            ),
            ("NavigationVectorEnv, in this process", 2, vector_envs(actions, 2, workers=1, **ours)),
            ("NavigationVectorEnv, 2 workers", 2, vector_envs(actions, 2, workers=2, **ours)),
            (
                f"NavigationVectorEnv, 2 workers x {BLOCK} envs",
                2 * BLOCK,
                vector_envs(actions, 2 * BLOCK, workers=2, **ours),
            ),
        ]
        for name, n, rate in candidates:
            wall.add_row(lidar_name, name, str(n), f"{rate:.0f}", f"{rate / one:.2f}x")
        scaling[lidar_name] = [rate / one for _, _, rate in candidates[3:]]
    console.print(wall)

    def verdict(value, aim):
        return "met" if value >= aim else "NOT met"

    # Rates are steps / time: a ratio of rates is the inverse ratio of the times.
    ratio = median_ratio(times, 0, 5)
    console.print(
        f"ground-truth env with the grid lidar vs today's env: {ratio:.2f}x "
        f"(target >= {AIM_GRID_VS_TODAY:g}x: {verdict(ratio, AIM_GRID_VS_TODAY)}; "
        f"vs today's env code on this simulator {median_ratio(times, 1, 5):.2f}x)"
    )
    ratio = median_ratio(times, 2, 3)
    console.print(
        f"ground-truth env vs the raw simulator loop (PyBullet lidar): {ratio:.2f}x "
        f"(target >= {AIM_ENV_VS_RAW:g}x: {verdict(ratio, AIM_ENV_VS_RAW)}; "
        f"grid lidar: {median_ratio(times, 4, 5):.2f}x)"
    )
    best = max(scaling["PyBullet"])
    console.print(
        f"2 async workers vs one env (PyBullet lidar, NavigationVectorEnv): "
        f"{scaling['PyBullet'][0]:.2f}x with 1 env each, {scaling['PyBullet'][1]:.2f}x with "
        f"{BLOCK} each; grid lidar {scaling['grid'][0]:.2f}x, {scaling['grid'][1]:.2f}x "
        f"(target >= {AIM_TWO_WORKERS:g}x: {verdict(best, AIM_TWO_WORKERS)}; needs 2 free "
        f"cores, {load_note()})"
    )


if __name__ == "__main__":
    main()
