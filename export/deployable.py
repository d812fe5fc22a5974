"""The deployable policy: what the device computes, as one torch module.

raw measured state (physical units) -> wrapped angles -> previous action appended -> scaled
(noise-free: the device measures, it does not add noise) -> augmentations of the wrapped state
(each times its scale) -> MLP -> deterministic mean -> clip to [-1, 1] -> times action_scale.

This follows ``plants.observation.Observer`` without noise and evaluates the augmentations with
``plants.augment.torch_function``, so training, this module and the generated C (which is generated
from this module's parts only) share one definition. Two choices that are the device's, not
training's, and that the C mirrors exactly:

* Angles are wrapped in float32 as ``r = fmod(a + pi, 2 pi); r += 2 pi if r < 0; r - pi``, with
  pi and 2 pi rounded to float32. fmod is exact, so the C can reproduce it bit for bit.
* Non-finite input, or a finite input so large that the network's output is not finite, gives
  action 0 (no force) instead of NaN; the device then feeds back 0 as the previous action,
  because 0 is what it applied.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from plants.augment import select, torch_function
from plants.batch_env import BatchedTask
from plants.system import System

PI_F32 = float(np.float32(np.pi))
TWO_PI_F32 = float(np.float32(2 * np.pi))

OK = 0
ERR_INPUT_NONFINITE = -1
"""an input (state or previous action) is NaN or Inf"""
ERR_OUTPUT_NONFINITE = -2
"""finite input, but the network's output is not finite (overflow)"""


def wrap_angle_f32(a: torch.Tensor) -> torch.Tensor:
    """[-pi, pi) in float32, exactly as the generated C does it."""
    r = torch.fmod(a + PI_F32, TWO_PI_F32)
    r = torch.where(r < 0, r + TWO_PI_F32, r)
    return r - PI_F32


class DeployablePolicy(nn.Module):
    """forward(state (N, n_state), prev_action (N, n_act)) -> (action in [-1, 1], command)."""

    def __init__(self, system: System, augmentation_group: str, mlp: nn.Module):
        super().__init__()
        self.system, self.augmentation_group = system, augmentation_group
        self.augmentations = select(system.augmentations, system.augmentation_groups,
                                    augmentation_group)
        self.augment = torch_function(system.state_symbols, self.augmentations)
        self.mlp = mlp.float().eval()
        self.register_buffer("angles", torch.tensor(system.angle_state))
        self.register_buffer("obs_scales", torch.tensor(system.obs_scales, dtype=torch.float32))
        self.register_buffer("action_scale",
                             torch.tensor(system.action_scale, dtype=torch.float32))

    @property
    def n_in(self) -> int:
        return self.system.n_obs + len(self.augmentations)

    def observation(self, state: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
        """The network input (N, n_in): scaled observation, then scaled augmentations."""
        measured = torch.where(self.angles, wrap_angle_f32(state), state)
        raw = torch.cat([measured, prev_action], dim=-1)
        return torch.cat([raw * self.obs_scales, self.augment(measured)], dim=-1)

    def forward_with_status(self, state: torch.Tensor, prev_action: torch.Tensor):
        """(action, command, status) with status OK, ERR_INPUT_NONFINITE or ERR_OUTPUT_NONFINITE per row."""
        state = state.to(torch.float32)
        prev_action = prev_action.to(torch.float32)
        finite_in = torch.isfinite(state).all(-1) & torch.isfinite(prev_action).all(-1)
        # Non-finite rows are computed on zeros so that no NaN reaches the output.
        safe_state = torch.where(finite_in[:, None], state, torch.zeros_like(state))
        safe_prev = torch.where(finite_in[:, None], prev_action, torch.zeros_like(prev_action))
        mean = self.mlp(self.observation(safe_state, safe_prev))
        finite_out = torch.isfinite(mean).all(-1)
        ok = finite_in & finite_out
        bound = self.system.action_bound
        action = torch.where(ok[:, None], mean.clamp(-bound, bound), torch.zeros_like(mean))
        status = torch.where(finite_in, torch.where(finite_out, OK, ERR_OUTPUT_NONFINITE),
                             ERR_INPUT_NONFINITE)
        return action, action * self.action_scale, status

    def forward(self, state: torch.Tensor, prev_action: torch.Tensor):
        action, command, _ = self.forward_with_status(state, prev_action)
        return action, command

    @torch.no_grad()
    def rollout_step(self, state: np.ndarray, prev_action: np.ndarray):
        """numpy convenience: (action, command, status) as float32/int arrays."""
        a, c, s = self.forward_with_status(torch.as_tensor(state, dtype=torch.float32),
                                           torch.as_tensor(prev_action, dtype=torch.float32))
        return a.numpy(), c.numpy(), s.numpy()


def rollout_states(policy: DeployablePolicy, n_envs=64, steps=80, seed=0):
    """(states, previous actions) of noise-free seeded rollouts of the batched system under
    ``policy``, every step of every env in order."""
    task = BatchedTask(policy.system, n_envs, policy.augmentation_group, seed=seed, noise=False)
    task.reset()
    states, prevs = [], []
    for _ in range(steps):
        s = task.state().astype(np.float32)
        p = task.prev_action.astype(np.float32)
        a, _, _ = policy.rollout_step(s, p)
        states.append(s), prevs.append(p)
        _, term, trunc, _ = task.step(a)
        done = np.flatnonzero(term | trunc)
        if len(done):
            task.reset(done)
    return np.concatenate(states), np.concatenate(prevs)
