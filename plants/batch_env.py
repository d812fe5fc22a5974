"""Many copies of a system's task stepped together by ``mujoco.batch.Batch``.

Observations, rewards, resets and success bookkeeping are numpy over all copies: there is no
Python loop per simulation. ``plants.vec_env`` exposes this as a stable-baselines3 VecEnv.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import mujoco.batch
import numpy as np

from plants.observation import Observer
from plants.system import System, TaskParams

ENV_BYTES = 16_384
"""memory one simulation of a batch takes, rounded up (measured: 0.5 kB a cart-pole, 11 kB a
quadruped): what an episode count is checked against before a batch is made"""


@dataclass
class EpisodeStats:
    """Completed episodes since the last ``pop_stats``."""

    episodes: int = 0
    terminated: int = 0
    return_sum: float = 0.0
    length_sum: int = 0
    successes: dict[str, int] = field(default_factory=dict)

    def rates(self) -> dict[str, float]:
        n = max(self.episodes, 1)
        return {k: v / n for k, v in self.successes.items()}


def make_task(system: System, n_envs: int, *args, **kwargs) -> "BatchedTask":
    """The batched task of ``system``: its own ``task_class`` or the generic one."""
    return (system.task_class or BatchedTask)(system, n_envs, *args, **kwargs)


class BatchedTask:
    """``n_envs`` simulations of one system's task (the caller resets finished episodes)."""

    def __init__(self, system: System, n_envs: int, augmentation_group: str = "both",
                 episode_steps: int | None = None, task: TaskParams = TaskParams(),
                 seed: int = 0, nthread: int = 0, noise: bool = True):
        if n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {n_envs}")
        self.system, self.task, self.n_envs = system, task, n_envs
        self.observer = self.make_observer(augmentation_group)
        self.model = mujoco.MjModel.from_xml_path(str(system.mjcf_path))
        self.batch = mujoco.batch.Batch(self.model, n_envs, nthread)
        self._qpos, self._qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self._ctrl = self.batch.bind("ctrl")
        self.episode_steps = episode_steps or int(round(
            system.default_episode_seconds / system.control_dt()))
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.prev_action = np.zeros((n_envs, system.n_action))
        self.t = np.zeros(n_envs, dtype=np.int64)
        self.returns = np.zeros(n_envs)
        self.stats = EpisodeStats(successes={m: 0 for m in system.success_metrics})
        self._npos = len(system.qpos_index)
        self.render_mode = None  # SB3's VecEnv asks; nothing is rendered

    def make_observer(self, augmentation_group: str):
        """The observation pipeline (``dim`` and a call); tasks with their own override it."""
        return Observer(self.system, augmentation_group)

    # -- state -----------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """Measured state (n, n_state): positions then velocities."""
        return np.concatenate([self._qpos[:, self.system.qpos_index], self._qvel], axis=1)

    def set_state(self, state: np.ndarray, ids: np.ndarray | None = None) -> None:
        ids = np.arange(self.n_envs) if ids is None else ids
        self._qpos[np.ix_(ids, self.system.qpos_index)] = state[:, : self._npos]
        self._qvel[ids] = state[:, self._npos:]

    def sample_initial_state(self, n: int) -> np.ndarray:
        return self.rng.uniform(self.system.init_low, self.system.init_high, (n, self.system.n_state))

    def observe(self, ids: np.ndarray | None = None) -> np.ndarray:
        """Noisy (when enabled) observations of all simulations, or of ``ids``."""
        state, prev = self.state(), self.prev_action
        if ids is not None:
            state, prev = state[ids], prev[ids]
        noise = self.rng.uniform(-1, 1, (len(state), self.system.n_obs)) if self.noise else None
        return self.observer(state, prev, noise)

    def reset(self, ids: np.ndarray | None = None, initial_state: np.ndarray | None = None) -> None:
        ids = np.arange(self.n_envs) if ids is None else np.asarray(ids)
        if initial_state is None:
            initial_state = self.sample_initial_state(len(ids))
        self.set_state(initial_state, ids)
        self.prev_action[ids] = 0.0
        self.t[ids] = 0
        self.returns[ids] = 0.0

    # -- stepping --------------------------------------------------------------------------
    def step(self, action: np.ndarray):
        """Apply actions (clipped to +-``system.action_bound``) for one control step; returns (reward, terminated, truncated,
        state), each per simulation, ``state`` the measured state after the step.

        Finished episodes are counted in ``stats`` but not reset here: the caller observes them
        and resets them (``reset(ids)``, as ``plants.vec_env`` does)."""
        bound = self.system.action_bound
        action = np.clip(np.asarray(action, dtype=np.float64).reshape(self.n_envs, -1), -bound, bound)
        self._ctrl[:] = action * self.system.action_scale
        self.batch.step(nstep=self.system.control_substeps)
        state = self.state()
        reward = self.system.reward(state, action, self.task)
        self.prev_action = action
        self.t += 1
        self.returns += reward
        terminated = self.system.terminated(state) | ~np.isfinite(state).all(axis=1)
        truncated = (self.t >= self.episode_steps) & ~terminated
        self._book(state, terminated, truncated)
        return reward, terminated, truncated, state

    def _book(self, state, terminated, truncated) -> None:
        done = terminated | truncated
        if not done.any():
            return
        s = self.stats
        s.episodes += int(done.sum())
        s.terminated += int(terminated.sum())
        s.return_sum += float(self.returns[done].sum())
        s.length_sum += int(self.t[done].sum())
        for name, ok in self.final_success(state, np.flatnonzero(truncated)).items():
            s.successes[name] += int(ok.sum())

    def final_success(self, state: np.ndarray, ids: np.ndarray) -> dict[str, np.ndarray]:
        """Success metrics of the simulations ``ids`` whose episodes end now (not terminated),
        judged from their final ``state``; a task with episode-long metrics overrides it."""
        return self.system.success(state[ids])

    def final_errors(self, ids: np.ndarray) -> dict[str, np.ndarray]:
        """The system's ``error_metrics`` of the simulations ``ids``, NaN where an episode gave
        none; a task with error metrics overrides it."""
        return {}

    def final_episodes(self, ids: np.ndarray) -> dict[str, np.ndarray]:
        """Per-episode values of the simulations ``ids`` beyond the success flags and errors
        (e.g. the quadruped's command and highest apex, for a scatter); none by default."""
        return {}

    def final_summary(self, ids: np.ndarray) -> dict[str, float]:
        """The system's ``summary_metrics`` over the simulations ``ids`` (one evaluation, one
        episode each); a task with summary metrics overrides it."""
        return {}

    def pop_stats(self) -> EpisodeStats:
        stats, self.stats = self.stats, EpisodeStats(
            successes={m: 0 for m in self.system.success_metrics})
        return stats
