"""stable-baselines3 ``VecEnv`` over ``BatchedTask``, honouring its contract: auto-reset,
``terminal_observation`` and ``TimeLimit.truncated`` (so time-outs are bootstrapped), and the
``episode`` info that SB3's logger reads."""
from __future__ import annotations

import time
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from plants.batch_env import BatchedTask


class BatchedVecEnv(VecEnv):
    def __init__(self, task: BatchedTask, reward_scale: float = 1.0):
        """``reward_scale`` multiplies the rewards the learner sees (not the episode returns
        reported in infos): with the clipped value loss the values must be O(1)."""
        self.task = task
        self.reward_scale = reward_scale
        n_obs = task.observer.dim
        obs_space = gym.spaces.Box(-np.inf, np.inf, (n_obs,), np.float32)
        bound = task.system.action_bound
        act_space = gym.spaces.Box(-bound, bound, (task.system.n_action,), np.float32)
        super().__init__(task.n_envs, obs_space, act_space)
        self._actions: np.ndarray | None = None
        self._t0 = time.time()

    def reset(self) -> np.ndarray:
        seed = self._seeds[0]
        if seed is not None:
            self.task.rng = np.random.default_rng(seed)
        self._reset_seeds()
        self.task.reset()
        return self.task.observe()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        task = self.task
        returns = task.returns  # reset() replaces rows, so read the totals first
        reward, terminated, truncated, _ = task.step(self._actions)
        obs = task.observe()
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        ids = np.flatnonzero(done)
        if len(ids):
            elapsed = round(time.time() - self._t0, 6)
            for i in ids:
                infos[i] = {
                    "terminal_observation": obs[i].copy(),
                    "TimeLimit.truncated": bool(truncated[i]),
                    "episode": {"r": float(returns[i]), "l": int(task.t[i]), "t": elapsed},
                }
            task.reset(ids)
            obs[ids] = task.observe(ids)
        return obs, (reward * self.reward_scale).astype(np.float32), done, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.task, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.task, attr_name, value)

    def env_method(self, method_name: str, *args, indices: VecEnvIndices = None, **kwargs):
        return [getattr(self.task, method_name)(*args, **kwargs)]

    def env_is_wrapped(self, wrapper_class, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._get_indices(indices))

    def _get_indices(self, indices: VecEnvIndices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else list(indices)
