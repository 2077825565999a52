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
with lean infos, against **one env**: one env of the same kind made by
``gymnasium.make``, stepped in this process. **2 workers** is ``workers=2``: this process
and one forked worker, each stepping a block of ``k`` envs per vector step
(``k`` in :data:`BLOCKS`); ``1 process x k`` is ``workers=1``, the same block alone.
Beside the wall clock each row gives the CPU time of all its processes per env step, and
the last lines the CPU the two processes spend per vector step beyond twice the same
block alone (waking, waiting, copying): the coordination cost, which the machine's load
inflates less than it inflates the wall clock. Episode resets are included where
episodes end; each loop runs ``REPEATS`` times and the best run counts; single-process
loops are timed in CPU seconds (the machine is shared), vector envs on the wall clock
(they need 2 free cores: the load average is printed beside). The last lines give one
acceptance item each, with its target. Run with ``make bench``.
"""

import os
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
# Envs per process of the vector envs (each process steps a block of this many in turn).
BLOCKS = (1, 2, 4, 8, 16)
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


def worker_cpu_seconds(pids):
    """CPU seconds (user and system) the processes ``pids`` have used so far (Linux)."""
    ticks = 0
    for pid in pids:
        with open(f"/proc/{pid}/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()
        ticks += int(fields[11]) + int(fields[12])  # utime, stime
    return ticks / os.sysconf("SC_CLK_TCK")


def vector_envs(actions, n_envs, **kwargs):
    """A ``gymnasium.make_vec`` vector env of ``n_envs`` envs (autoreset), every env driven
    by ``actions``: ``(wall, cpu)`` seconds per vector step, wall the best of
    ``REPEATS`` runs, cpu the mean over them of this process's and its workers' CPU time."""
    envs = gym.make_vec(ENV_ID, num_envs=n_envs, **kwargs)
    envs.reset(seed=SEED)
    batch = np.repeat(actions[:, None, :], n_envs, axis=1)
    procs = getattr(envs.unwrapped, "_procs", None) or getattr(envs.unwrapped, "processes", [])
    pids = [proc.pid for proc in procs]

    def run():
        for a in batch:
            envs.step(a)

    cpu0 = cpu_clock() + worker_cpu_seconds(pids)
    wall = best_seconds(run, REPEATS) / len(batch)
    cpu = (cpu_clock() + worker_cpu_seconds(pids) - cpu0) / (REPEATS * len(batch))
    envs.close()
    return wall, cpu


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
    # "One env": one env made by gymnasium.make, stepped in this process. "2 workers":
    # NavigationVectorEnv(workers=2), i.e. this process and one forked worker, each
    # stepping a block of k envs per vector step; "1 process": workers=1, k envs here.
    lean = {"info": "lean"}
    wall = Table(title=f"vector envs, lean infos, wall clock ({load_note()} at the start)")
    columns = ("lidar", "vector env", "envs", "steps/s", "vs one env", "us/step", "CPU us/env step")
    for col in columns:
        wall.add_column(col, justify="left" if col in ("lidar", "vector env") else "right")
    scaling, extra_cpu = {}, {}
    for lidar_name, kwargs in (("PyBullet", lean), ("grid", {**lean, **grid})):
        one = single_env(actions, clock=time.perf_counter, **kwargs)
        one_cpu = 1.0 / single_env(actions, **kwargs)
        wall.add_row(
            lidar_name,
            "one env (baseline)",
            "1",
            f"{one:.0f}",
            "1.00x",
            f"{1e6 / one:.0f}",
            f"{1e6 * one_cpu:.0f}",
        )
        ours = {"vectorization_mode": "vector_entry_point", **kwargs}
        runs = [("gymnasium async, 2 workers", 2, None, {"vectorization_mode": "async", **kwargs})]
        for k in BLOCKS:
            runs.append((f"NavigationVectorEnv, 1 process x {k}", k, None, {"workers": 1, **ours}))
            runs.append((f"NavigationVectorEnv, 2 workers x {k}", 2 * k, k, {"workers": 2, **ours}))
        scaling[lidar_name], extra_cpu[lidar_name] = {}, {}
        alone_cpu = None
        for name, n, k, vector_kwargs in runs:
            seconds, cpu = vector_envs(actions, n, **vector_kwargs)
            wall.add_row(
                lidar_name,
                name,
                str(n),
                f"{n / seconds:.0f}",
                f"{n / seconds / one:.2f}x",
                f"{1e6 * seconds:.0f}",
                f"{1e6 * cpu / n:.0f}",
            )
            if k is None:
                alone_cpu = cpu
            elif alone_cpu is not None:
                scaling[lidar_name][k] = n / seconds / one
                # CPU the two processes spend per vector step beyond twice what the same
                # block costs alone (the row before): what crossing processes costs.
                extra_cpu[lidar_name][k] = 1e6 * (cpu - 2.0 * alone_cpu)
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
    for lidar_name in scaling:
        ratios = scaling[lidar_name]
        best = max(ratios, key=ratios.get)
        per_k = ", ".join(f"{ratios[k]:.2f}x with {k}" for k in BLOCKS)
        cpu = ", ".join(f"{extra_cpu[lidar_name][k]:.0f}" for k in BLOCKS)
        console.print(
            f"2 workers (this process + 1 forked, k envs each) vs one env, {lidar_name} lidar: "
            f"{ratios[best]:.2f}x with k = {best} (target >= {AIM_TWO_WORKERS:g}x: "
            f"{verdict(ratios[best], AIM_TWO_WORKERS)}); {per_k}; the second process costs "
            f"{cpu} us CPU per vector step beyond its block; wall-clock scaling needs 2 free "
            f"cores, {load_note()}"
        )


if __name__ == "__main__":
    main()
