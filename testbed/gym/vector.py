"""Navigation envs stepped in blocks, in worker processes, over shared memory.

:class:`NavigationVectorEnv` is a Gymnasium :class:`~gymnasium.vector.VectorEnv` of
``num_envs`` :class:`~testbed.gym.env.NavigationEnv` s made for throughput on few cores:

- **Blocks**: ``workers`` processes, this one included, each step a contiguous block of
  the envs in turn: this process steps the first block while forked workers step the
  others (``workers=1``: every env here). The cost of crossing processes is paid once per
  worker and vector step, not once per env, and no core waits on a parent that only
  relays; more envs per worker spread that cost over more env steps.
- **Semaphores, not messages**: a vector step wakes each worker by releasing its
  semaphore and waits for the worker's, with nothing sent: the actions are read from and
  the results written to shared memory, and only resets, renders, errors and closing go
  through a pipe. A semaphore round trip costs about half a pipe message and its reply.
- **Shared memory, no pickling**: actions, observations, rewards, flags and every info
  value (:func:`~testbed.gym.env.info_fields`, lean or full) sit in one shared anonymous
  mapping the workers write in place.
- **Shared world assets**: the world, its grid and spawn cells (and the grid lidar's
  raster and lookup table) are built once, in this process, before the workers are
  forked, which inherit them instead of rebuilding them.

Semantics are those of ``gymnasium.make_vec(..., vectorization_mode="sync")`` on the same
envs: ``reset(seed=s)`` seeds env ``i`` with ``s + i``, autoreset is Gymnasium's
``NEXT_STEP`` (the step after an episode ends resets that env: reward 0, no flags, the
reset's observation and info), infos are batched as ``SyncVectorEnv`` batches them
(``info[key]`` of shape ``(num_envs, ...)`` and its mask ``info["_" + key]``), and each
episode is truncated at ``max_episode_steps`` (as :class:`~gymnasium.wrappers.TimeLimit`
truncates it). So one seed gives the same trajectories whatever the vectorisation
(``tests/gym/test_vector.py``). Made by
``gymnasium.make_vec(id, num_envs, vectorization_mode="vector_entry_point", workers=2)``
or directly (``make_vec``'s default mode for these ids). Workers are forked (Linux, macOS).

For training libraries (Stable-Baselines3, :mod:`testbed.gym.agents.block_vec_env`):

- ``autoreset_mode=AutoresetMode.SAME_STEP`` resets an env in the step its episode ends,
  as ``SyncVectorEnv`` does in that mode: the reset's observation and info, the final ones
  in ``info["final_obs"]`` and ``info["final_info"]``.
- ``wrap(env, i)`` wraps env ``i`` (in its :class:`~gymnasium.wrappers.TimeLimit`) in the
  process that steps it, e.g. in a monitor writing a log per env.
- Whatever a step's info holds beyond the shared fields (a wrapper's episode summary) and
  an ended episode's final observation and info are pickled, only on the steps that have
  them, through the pipe; :meth:`NavigationVectorEnv.step_per_env` returns each env's
  info as its own dict instead of batched, and :meth:`NavigationVectorEnv.call_each` runs
  a function on each env where it lives (to read or set a wrapper's attribute).
"""

from __future__ import annotations

import itertools
import mmap
import multiprocessing as mp
import weakref
from collections.abc import Callable, Iterable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from numpy.typing import ArrayLike, NDArray

from testbed.gym.blocks import (
    NOTES,
    PIPE,
    STEP,
    Block,
    BlockMaker,
    Buffers,
    Note,
    Worker,
    Wrap,
    reported,
    shutdown,
)
from testbed.gym.env import info_fields, resolve_config, spaces
from testbed.gym.spawn import world_assets
from testbed.sim.grid_lidar import GridLidar
from worlds.errors import InputError

# A vector step's observations, rewards, terminated and truncated flags (copies).
_Results = tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]


class NavigationVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` navigation envs in ``workers`` processes (see the module docstring).

    Args:
        num_envs: Number of envs.
        workers: Processes stepping the envs, this one included (1 to ``num_envs``),
            each a contiguous block; 1 steps them all in this process.
        max_episode_steps: Truncation of each episode (``None``: none); ``make_vec``
            passes the registered limit.
        autoreset_mode: ``NEXT_STEP`` (Gymnasium's default) or ``SAME_STEP``, as
            ``SyncVectorEnv`` implements them (an :class:`~gymnasium.vector.AutoresetMode`
            or its value).
        wrap: ``wrap(env, i)`` returns env ``i`` (in its ``TimeLimit``) wrapped, called in
            the process that steps it (after the fork: it may open files); ``None``: bare.
        **env_kwargs: Arguments of :class:`~testbed.gym.env.NavigationEnv` (``world``,
            ``config``, ``cost_layer`` and config fields), the same for every env.

    Raises:
        InputError: A bad number of envs or workers, autoreset mode, or env argument.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012 (gymnasium API)

    def __init__(
        self,
        num_envs: int,
        workers: int = 1,
        max_episode_steps: int | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        wrap: Wrap | None = None,
        **env_kwargs: Any,
    ) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise InputError(f"must be a positive integer, got {num_envs!r}", field="num_envs")
        if not (isinstance(workers, int) and 1 <= workers <= num_envs):
            raise InputError(
                f"must be an integer from 1 to num_envs ({num_envs}), got {workers!r}",
                field="workers",
            )
        modes = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP)
        if autoreset_mode not in modes and autoreset_mode not in [m.value for m in modes]:
            raise InputError(
                f"unsupported autoreset mode {autoreset_mode!r}",
                field="autoreset_mode",
                hint="use NEXT_STEP or SAME_STEP",
            )
        mode = AutoresetMode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        overrides = {
            k: v
            for k, v in env_kwargs.items()
            if k not in ("world", "config", "cost_layer", "render_mode")
        }
        config = resolve_config(env_kwargs.get("config"), overrides)
        world = env_kwargs.get("world")
        self._prebuild(config, config.world if world is None else world)
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = spaces(config)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = env_kwargs.get("render_mode")
        self.closed = False
        fields = info_fields(config, env_kwargs.get("cost_layer") is not None)
        self._buffers = Buffers(num_envs, self.single_observation_space.shape[0], fields)
        bounds = np.linspace(0, num_envs, workers + 1).round().astype(int).tolist()
        (lo, hi), *others = itertools.pairwise(bounds)
        args = (self._buffers, env_kwargs, max_episode_steps, mode == AutoresetMode.SAME_STEP, wrap)
        self._notes: list[Note] = []
        self._workers: list[Worker] = []
        # Each worker's "what to do when woken" slot, shared with it.
        self._commands = np.frombuffer(mmap.mmap(-1, 8 * workers), np.int64)
        # This process's envs first: a bad argument fails here, as the env's own error.
        # Forked workers inherit their PyBullet clients' memory untouched (shared pages).
        self._block = Block(lo, hi, *args)
        try:
            self._start_workers(others, args)
        except BaseException:
            self._block.close()
            raise
        self._finalizer = weakref.finalize(self, shutdown, self._block, self._workers)

    @property
    def _procs(self) -> list[mp.process.BaseProcess]:
        """The worker processes."""
        return [w.proc for w in self._workers]

    @staticmethod
    def _prebuild(config: Any, world: Any) -> None:
        """Build the world's shared assets here, so forked workers inherit them."""
        assets = world_assets(world, config.grid_resolution_m, config.spawn_clearance_m)
        if config.lidar.backend != "pybullet":
            GridLidar(assets.world, config.lidar)

    def _start_workers(self, blocks: list[tuple[int, int]], args: tuple[Any, ...]) -> None:
        if not blocks:
            return
        context = mp.get_context("fork")
        for slot, (lo, hi) in enumerate(blocks):
            self._workers.append(Worker(context, slot, BlockMaker(lo, hi, args), self._commands))
        try:
            self._collect()
        except BaseException:
            shutdown(None, self._workers)
            raise

    def _command(self, command: str, *args: Any) -> list[Any]:
        """Run a block method on every block through the pipes; its values, this
        process's block first."""
        if self.closed:
            raise RuntimeError("this NavigationVectorEnv is closed")
        for w in self._workers:
            w.conn.send((command, args))
            w.wake_for(PIPE)
        try:
            value = getattr(self._block, command)(*args)
        except BaseException:
            self._collect(report=False)  # read the workers' replies; this error comes first
            raise
        return [value, *self._collect()]

    def _collect(self, report: bool = True) -> list[Any]:
        """Every worker's reply value; raise the first failure's traceback if ``report``."""
        values, errors = [], []
        for w in self._workers:
            status, detail = w.conn.recv()
            (values if status == "ok" else errors).append(detail)
        return reported(values, errors, report)

    def _step_blocks(self, actions: ArrayLike) -> None:
        """Step every block: wake the workers, step this process's block, wait for them;
        every block's notes in :attr:`_notes`, in env order."""
        shape = np.shape(actions)
        if shape != (self.num_envs, 2):
            raise InputError(
                f"need actions of shape ({self.num_envs}, 2), got {shape}", field="actions"
            )
        if self.closed:
            raise RuntimeError("this NavigationVectorEnv is closed")
        self._buffers.arrays["action"][:] = actions  # converted to float64 in place
        for w in self._workers:
            w.wake_for(STEP)
        try:
            self._block.step()
        except BaseException:
            self._wait_steps(report=False)  # let the workers finish; this error comes first
            raise
        self._notes = self._block.notes + self._wait_steps()

    def _wait_steps(self, report: bool = True) -> list[Note]:
        """Wait for every worker's step; their notes, or a raise of the first failure's
        traceback if ``report``."""
        errors, notes = [], []
        for w in self._workers:
            w.wait()
            if self._commands[w.slot] < 0:
                errors.append(w.conn.recv()[1])
            elif self._commands[w.slot] == NOTES:
                notes += w.conn.recv()
        reported([], errors, report)
        return notes

    def _reset_blocks(
        self, seed: int | list[int | None] | None, options: dict[str, Any] | None
    ) -> None:
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise InputError(f"need {self.num_envs} seeds, got {len(seeds)}", field="seed")
        self._command("reset", seeds, options)
        self._notes = []

    # --------------------------------------------------------------- gymnasium API

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every env; ``seed`` an int (env ``i`` gets ``seed + i``), a list or None."""
        self._reset_blocks(seed, options)
        return self._buffers.arrays["obs"].copy(), self._buffers.infos()

    def step(self, actions: ArrayLike) -> tuple[*_Results, dict[str, Any]]:
        """Step every env (NEXT_STEP: or reset those whose episode ended at the last step)."""
        self._step_blocks(actions)
        infos = self._buffers.infos()
        for i, extra, final in self._notes:
            if final is not None:
                infos = self._add_info(infos, {"final_obs": final[0], "final_info": final[1]}, i)
            infos = self._add_info(infos, extra, i)
        return (*self._results(), infos)

    def reset_per_env(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], list[dict[str, Any]]]:
        """:meth:`reset`, with each env's info as its own dict instead of batched."""
        self._reset_blocks(seed, options)
        return self._buffers.arrays["obs"].copy(), self._buffers.env_infos()

    def step_per_env(self, actions: ArrayLike) -> tuple[*_Results, list[dict[str, Any]]]:
        """:meth:`step`, with each env's info as its own dict instead of batched (for
        adapters to libraries that want them so): ``infos[i]`` holds what ``info`` holds
        at ``i`` (the shared fields as numpy scalars and arrays; at a SAME_STEP episode end
        also ``final_obs`` and ``final_info``, the final step's info as the env gave it)."""
        self._step_blocks(actions)
        infos = self._buffers.env_infos()
        for i, extra, final in self._notes:
            if final is not None:
                infos[i]["final_obs"], infos[i]["final_info"] = final
            infos[i].update(extra)
        return (*self._results(), infos)

    def _results(self) -> _Results:
        b = self._buffers.arrays
        return b["obs"].copy(), b["reward"].copy(), b["terminated"].copy(), b["truncated"].copy()

    def call_each(
        self, function: Callable[[gym.Env], Any], indices: Iterable[int] | None = None
    ) -> list[Any]:
        """``function(env)`` for each env (all, or those of ``indices``), run in the
        process that steps the env, e.g. to read or set a wrapper's attribute.

        Args:
            function: Called with the env (in its wrappers); it and its values are pickled
                to and from workers (a module-level function or a ``functools.partial``).
            indices: Env indices; ``None``: every env.

        Returns:
            The values in the order of ``indices``.
        """
        wanted = list(range(self.num_envs) if indices is None else indices)
        values = dict(
            pair for block in self._command("apply", function, frozenset(wanted)) for pair in block
        )
        return [values[i] for i in wanted]

    def render(self) -> tuple[Any, ...] | None:
        """Every env's frame (``render_mode="rgb_array"``), as ``SyncVectorEnv`` gives them;
        frames from workers are pickled, so render at a display's rate, not every step."""
        if self.render_mode is None:
            gym.logger.warn("render() without render_mode; make the envs with render_mode")
            return None
        return tuple(frame for block in self._command("render") for frame in block)

    def close_extras(self, **kwargs: Any) -> None:
        """Close the envs and stop the workers."""
        self._finalizer()
