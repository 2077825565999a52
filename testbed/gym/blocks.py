"""The machinery of :class:`~testbed.gym.vector.NavigationVectorEnv`: blocks of envs
writing their steps into shared memory, and the forked workers that step them.

A :class:`Block` steps envs ``lo .. hi - 1`` in turn and writes each step into
:class:`Buffers`, arrays over one shared anonymous mapping; a :class:`Worker` is a forked
process (:func:`serve`) stepping one block each time the parent releases its semaphore,
and running the block methods the parent sends through its pipe. See
:mod:`testbed.gym.vector` for why it is built so.
"""

from __future__ import annotations

import math
import mmap
import time
import traceback
from collections.abc import Callable, Mapping
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import TimeLimit
from numpy.typing import NDArray

from testbed.gym.env import NavigationEnv

# Seconds a closing worker gets to finish before it is terminated.
_CLOSE_TIMEOUT_S = 5.0
# Seconds between checks that a worker the parent waits for is still alive.
_ALIVE_CHECK_S = 1.0
# Seconds a process polls a semaphore before it sleeps on it: a wake-up that comes within
# it costs no trip through the scheduler (about 10-60 us on 2 cores); longer waits (a
# policy update between steps) sleep, so an idle worker does not hold a core.
_SPIN_S = 100e-6
# What a woken worker does (its slot of the shared "command" array): step its block, or
# read a command from its pipe; after a step it writes NOTES there when it sends the
# step's notes through the pipe (and -1 when the step failed).
STEP, PIPE, NOTES = 0, 1, 2

# ``wrap(env, i)``: env ``i`` of the vector in the wrappers it is stepped in.
Wrap = Callable[[gym.Env, int], gym.Env]
# What a block's step leaves beyond the shared arrays, for env ``i``: its info's keys
# beyond the shared fields, and, where its episode ended (SAME_STEP), the final
# observation and info.
Note = tuple[int, dict[str, Any], tuple[NDArray[np.float32], dict[str, Any]] | None]


class Buffers:
    """The vector step's arrays, views of one shared anonymous mapping (inherited by fork).

    Args:
        num_envs: Rows of every array.
        obs_dim: Observation length.
        fields: The info's keys with dtype and per-env shape.
    """

    def __init__(
        self, num_envs: int, obs_dim: int, fields: Mapping[str, tuple[type, tuple[int, ...]]]
    ) -> None:
        layout = {
            "action": (np.float64, (2,)),
            "obs": (np.float32, (obs_dim,)),
            "reward": (np.float64, ()),
            "terminated": (np.bool_, ()),
            "truncated": (np.bool_, ()),
            **{f"info.{k}": v for k, v in fields.items()},
        }
        sizes = {
            k: num_envs * math.prod(shape) * np.dtype(t).itemsize
            for k, (t, shape) in layout.items()
        }
        # Every array starts on an 8-byte boundary.
        offsets, total = {}, 0
        for k, size in sizes.items():
            offsets[k] = total
            total += -(-size // 8) * 8
        self._map = mmap.mmap(-1, max(total, 8))
        self.arrays: dict[str, NDArray[Any]] = {
            k: np.frombuffer(self._map, t, num_envs * math.prod(shape), offsets[k]).reshape(
                num_envs, *shape
            )
            for k, (t, shape) in layout.items()
        }
        self.info_keys = tuple(fields)
        self._info_arrays = [(k, self.arrays[f"info.{k}"]) for k in fields]
        a = self.arrays
        self._rows = (a["obs"], a["reward"], a["terminated"], a["truncated"])

    def write(
        self,
        i: int,
        obs: NDArray[np.float32],
        reward: float,
        terminated: bool,
        truncated: bool,
        info: Mapping[str, Any],
    ) -> None:
        """Store env ``i``'s step (or reset) in row ``i``."""
        obs_rows, rewards, terminateds, truncateds = self._rows
        obs_rows[i] = obs
        rewards[i] = reward
        terminateds[i] = terminated
        truncateds[i] = truncated
        for k, values in self._info_arrays:
            values[i] = info[k]

    def infos(self) -> dict[str, NDArray[Any]]:
        """The batched info (copies), with the all-true masks SyncVectorEnv would give."""
        n = len(self.arrays["reward"])
        out: dict[str, NDArray[Any]] = {}
        for k, values in self._info_arrays:
            out[k] = values.copy()
            out[f"_{k}"] = np.ones(n, np.bool_)
        return out

    def env_infos(self) -> list[dict[str, Any]]:
        """Each env's info as its own dict (of copies)."""
        copies = [(k, values.copy()) for k, values in self._info_arrays]
        return [{k: values[i] for k, values in copies} for i in range(len(self.arrays["reward"]))]


class Block:
    """Envs ``lo .. hi - 1`` of a vector, stepped in turn, results written to the buffers.

    Episodes are truncated here, as :class:`~gymnasium.wrappers.TimeLimit` truncates them
    (at the ``max_episode_steps``-th step), without a wrapper's call per step; envs given
    to ``wrap`` get a ``TimeLimit`` instead, so that their wrappers see the truncations.
    A step's :data:`Note` s are left in :attr:`notes`.
    """

    def __init__(
        self,
        lo: int,
        hi: int,
        buffers: Buffers,
        env_kwargs: Mapping[str, Any],
        max_episode_steps: int | None,
        same_step: bool,
        wrap: Wrap | None,
    ) -> None:
        self.lo = lo
        self.buffers = buffers
        self.envs: list[gym.Env] = [NavigationEnv(**env_kwargs) for _ in range(lo, hi)]
        if wrap is not None:
            if max_episode_steps is not None:
                self.envs = [TimeLimit(env, max_episode_steps) for env in self.envs]
                max_episode_steps = None
            self.envs = [wrap(env, lo + k) for k, env in enumerate(self.envs)]
        self.limit = math.inf if max_episode_steps is None else max_episode_steps
        self.same_step = same_step
        self.elapsed = [0] * (hi - lo)
        self.done = [False] * (hi - lo)
        self.notes: list[Note] = []
        self._fields = frozenset(buffers.info_keys)
        # Each env's row index and its action row (a view of the shared actions).
        actions = buffers.arrays["action"]
        self._members = [(lo + k, env, actions[lo + k]) for k, env in enumerate(self.envs)]

    def reset(self, seeds: list[int | None], options: dict[str, Any] | None) -> None:
        for k, env in enumerate(self.envs):
            obs, info = env.reset(seed=seeds[self.lo + k], options=options)
            self.buffers.write(self.lo + k, obs, 0.0, False, False, info)
            self.elapsed[k] = 0
            self.done[k] = False

    def step(self) -> None:
        write, done, elapsed = self.buffers.write, self.done, self.elapsed
        fields, n_fields = self._fields, len(self._fields)
        self.notes = notes = []
        for k, (i, env, action) in enumerate(self._members):
            final = None
            if done[k]:  # NEXT_STEP autoreset
                obs, info = env.reset()
                write(i, obs, 0.0, False, False, info)
                elapsed[k] = 0
                done[k] = False
            else:
                obs, reward, terminated, truncated, info = env.step(action)
                elapsed[k] += 1
                truncated = truncated or elapsed[k] >= self.limit
                if self.same_step and (terminated or truncated):
                    final = (obs, info)
                    obs, info = env.reset()
                    elapsed[k] = 0
                else:
                    done[k] = terminated or truncated
                write(i, obs, reward, terminated, truncated, info)
            if final is not None or len(info) > n_fields:
                notes.append((i, {key: v for key, v in info.items() if key not in fields}, final))

    def apply(self, function: Callable[[gym.Env], Any], wanted: frozenset[int]) -> list[Any]:
        """``(i, function(env))`` for each env ``i`` of this block in ``wanted``."""
        return [(i, function(env)) for i, env, _ in self._members if i in wanted]

    def render(self) -> list[Any]:
        return [env.render() for env in self.envs]

    def close(self) -> None:
        for env in self.envs:
            env.close()


class Worker:
    """A forked process stepping one block: its pipe, its two semaphores, its slot."""

    def __init__(
        self, context: Any, slot: int, make_block: BlockMaker, commands: NDArray[np.int64]
    ) -> None:
        self.slot = slot
        self.commands = commands
        self.wake, self.done = context.Semaphore(0), context.Semaphore(0)
        self.conn, child = context.Pipe()
        self.proc = context.Process(
            target=serve,
            args=(child, self.wake, self.done, commands, slot, make_block),
            daemon=True,
        )
        self.proc.start()
        child.close()

    def wake_for(self, command: int) -> None:
        """Wake the worker to ``STEP`` or to read a ``PIPE`` command."""
        self.commands[self.slot] = command
        self.wake.release()

    def wait(self) -> None:
        """Until the worker has released ``done``; raise if it died instead."""
        if poll(self.done):
            return
        while not self.done.acquire(timeout=_ALIVE_CHECK_S):
            if not self.proc.is_alive():
                raise RuntimeError(
                    f"a NavigationVectorEnv worker died (exit code {self.proc.exitcode})"
                )


def serve(
    conn: Connection,
    wake: Any,
    done: Any,
    command: NDArray[np.int64],
    slot: int,
    make_block: BlockMaker,
) -> None:
    """A worker: build its block, then, each time it is woken, step the block (``STEP``)
    or run the command read from the pipe (``PIPE``) until ``close``. A step's failure is
    flagged in ``command`` (``-1``) and its traceback sent through the pipe; a step's
    notes, when it has any, are flagged (``NOTES``) and sent likewise."""
    try:
        block = make_block()
    except Exception:  # reported to the parent, which raises it
        conn.send(("error", traceback.format_exc()))
        return
    conn.send(("ok", None))
    while True:
        if not poll(wake):
            wake.acquire()
        if command[slot] == STEP:
            notes = None
            try:
                block.step()
                notes = block.notes
            except Exception:  # reported to the parent, which raises it
                command[slot] = -1
                conn.send(("error", traceback.format_exc()))
            if notes:
                command[slot] = NOTES
            done.release()
            # Notes go after the release: the parent reads them once its wait is over, so
            # notes larger than the pipe's buffer cannot block this send.
            if notes:
                conn.send(notes)
            continue
        name, args = conn.recv()
        try:
            if name == "close":
                block.close()
                conn.send(("ok", None))
                return
            conn.send(("ok", getattr(block, name)(*args)))
        except Exception:  # reported to the parent, which raises it
            conn.send(("error", traceback.format_exc()))


class BlockMaker:
    """Builds a worker's block in the worker (after the fork)."""

    def __init__(self, lo: int, hi: int, args: tuple[Any, ...]) -> None:
        self.lo, self.hi, self.args = lo, hi, args

    def __call__(self) -> Block:
        return Block(self.lo, self.hi, *self.args)


def poll(semaphore: Any) -> bool:
    """Acquire ``semaphore`` if it is released within :data:`_SPIN_S`; whether it was."""
    deadline = time.perf_counter() + _SPIN_S
    while True:
        if semaphore.acquire(False):
            return True
        if time.perf_counter() > deadline:
            return False


def reported(values: list[Any], errors: list[str], report: bool) -> list[Any]:
    """``values``, or a raise of the first worker failure when there is one and ``report``."""
    if errors and report:
        raise RuntimeError(f"a NavigationVectorEnv worker failed:\n{errors[0]}")
    return values


def shutdown(block: Block | None, workers: list[Worker]) -> None:
    """Close the in-process block or ask every worker to close, then reap them."""
    if block is not None:
        block.close()
    for w in workers:
        try:
            w.conn.send(("close", ()))
        except (BrokenPipeError, OSError):
            continue
        w.wake_for(PIPE)
    for w in workers:
        try:
            if w.conn.poll(_CLOSE_TIMEOUT_S):
                w.conn.recv()
        except (EOFError, OSError):
            pass
        w.conn.close()
    for w in workers:
        w.proc.join(_CLOSE_TIMEOUT_S)
        if w.proc.is_alive():
            w.proc.terminate()
            w.proc.join()
