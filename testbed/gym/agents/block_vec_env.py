"""Stable-Baselines3's ``VecEnv`` over the block vector env (:mod:`testbed.gym.vector`).

:class:`BlockVecEnv` lets SB3 (PPO, its callbacks) train on a
:class:`~testbed.gym.vector.NavigationVectorEnv`: ``n_envs`` envs stepped in ``workers``
processes over shared memory, instead of ``DummyVecEnv`` (one process) or
``SubprocVecEnv`` (a process per env, a pickled message per env and step).

SB3's semantics, as ``DummyVecEnv`` gives them:

- The vector env runs in ``SAME_STEP`` autoreset mode: the step where an episode ends
  returns the reset's observation, with the final one in
  ``infos[i]["terminal_observation"]`` and that step's info (what the env's wrappers
  wrote, e.g. the ``Monitor``'s ``"episode"``) as ``infos[i]``; the reset's info goes to
  ``reset_infos[i]``. Every info has ``"TimeLimit.truncated"`` (truncated, not
  terminated). Rewards are float32, as ``DummyVecEnv`` buffers them (PPO adds the
  bootstrapped value of a truncated episode's final observation to them in place).
- Seeds: ``seed(s)`` (PPO calls it with its own seed) makes the next :meth:`reset` seed
  env ``i`` with ``s + i``; seeds and options are used once.
- ``get_attr``, ``set_attr``, ``env_method`` and ``env_is_wrapped`` act on each env in
  the process that steps it (through the vector env's pipes), on the env's outermost
  wrapper as ``DummyVecEnv`` does: ``set_attr("multiplier", lam)`` reaches every
  :class:`~testbed.gym.agents.ppo.LagrangianPenalty`.

The envs' wrappers (episode cost, monitor log, penalty) are the vector env's ``wrap``,
built in each worker around its envs. Stable-Baselines3 is the optional ``rl`` extra.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvStepReturn,
)

from testbed.gym.vector import NavigationVectorEnv
from worlds.errors import InputError


class BlockVecEnv(VecEnv):
    """SB3's ``VecEnv`` over a :class:`~testbed.gym.vector.NavigationVectorEnv`.

    Args:
        envs: The vector env, made with ``autoreset_mode=AutoresetMode.SAME_STEP``; this
            object owns it (closes it).

    Raises:
        InputError: ``envs`` autoresets at the next step.
    """

    def __init__(self, envs: NavigationVectorEnv) -> None:
        if envs.metadata["autoreset_mode"] != AutoresetMode.SAME_STEP:
            raise InputError(
                "Stable-Baselines3 needs the episode's reset in the step it ends",
                field="autoreset_mode",
                hint="make the NavigationVectorEnv with autoreset_mode=AutoresetMode.SAME_STEP",
            )
        self.envs = envs
        self._actions: NDArray[Any] | None = None
        super().__init__(envs.num_envs, envs.single_observation_space, envs.single_action_space)

    def reset(self) -> NDArray[np.float32]:
        """Reset every env with the pending seeds and options; the observations."""
        options = self._options[0]
        if any(o != options for o in self._options):
            raise InputError("reset options must be the same for every env", field="options")
        obs, self.reset_infos = self.envs.reset_per_env(
            seed=list(self._seeds), options=options or None
        )
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: NDArray[Any]) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, reward, terminated, truncated, infos = self.envs.step_per_env(self._actions)
        dones = terminated | truncated
        for i in np.flatnonzero(dones).tolist():
            reset_info = infos[i]
            terminal_obs = reset_info.pop("final_obs")
            infos[i] = reset_info.pop("final_info")
            infos[i]["terminal_observation"] = terminal_obs
            self.reset_infos[i] = reset_info
        for info, time_limit in zip(infos, (truncated & ~terminated).tolist(), strict=True):
            info["TimeLimit.truncated"] = time_limit
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.envs.close()

    def get_images(self) -> Sequence[NDArray[np.uint8] | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.envs.render())

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self.envs.call_each(partial(_get, name=attr_name), self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self.envs.call_each(partial(_set, name=attr_name, value=value), self._get_indices(indices))

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        call = partial(_call, name=method_name, args=method_args, kwargs=method_kwargs)
        return self.envs.call_each(call, self._get_indices(indices))

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return self.envs.call_each(
            partial(is_wrapped, wrapper_class=wrapper_class), self._get_indices(indices)
        )


def _get(env: gym.Env, name: str) -> Any:
    return env.get_wrapper_attr(name)


def _set(env: gym.Env, name: str, value: Any) -> None:
    setattr(env, name, value)


def _call(env: gym.Env, name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
    return env.get_wrapper_attr(name)(*args, **kwargs)
