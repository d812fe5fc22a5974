"""A single-simulation ``gymnasium`` environment over the same task, for users who want the
plain API (registered by name in ``plants/__init__.py``):

- ``gymnasium.make("tinypolicy/System-v0", system=NAME)`` for any system, a built-in name or a
  dotted module path (``system="tests.plants.pendulum"``);
- ``tinypolicy/<Name>-v0`` for each built-in system (``tinypolicy/Quadruped-v0``), and
  ``tinypolicy/CartpoleSwingup-v0``, the cartpole's task by its thesis name."""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from plants.batch_env import make_task
from plants.system import TaskParams
from plants.systems import get_system


class SystemEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, system: str = "cartpole", augmentation_group: str = "both",
                 episode_seconds: float | None = None, coupled_reward: bool = False,
                 sigma_switch: float = 4 * np.pi, noise: bool = True):
        sysdef = get_system(system)
        steps = None if episode_seconds is None else int(round(episode_seconds / sysdef.control_dt()))
        self.task = make_task(sysdef, 1, augmentation_group, steps,
                                TaskParams(coupled_reward, sigma_switch), nthread=1, noise=noise)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.task.observer.dim,), np.float32)
        self.action_space = gym.spaces.Box(-sysdef.action_bound, sysdef.action_bound,
                                           (sysdef.n_action,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.task.rng = np.random.default_rng(seed)
        initial = None if not options or "state" not in options else np.asarray(options["state"])[None]
        self.task.reset(initial_state=initial)
        return self.task.observe()[0], {"state": self.task.state()[0]}

    def step(self, action):
        reward, terminated, truncated, state = self.task.step(np.asarray(action)[None])
        info = {"state": state[0]}
        if truncated[0]:
            final = self.task.final_success(state, np.array([0]))
            info["success"] = {k: bool(v[0]) for k, v in final.items()}
        return self.task.observe()[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info
