"""Calibration data for quantisation: the network inputs the policy really sees on its own plant.

Seeded, noise-free closed-loop rollouts of the system's own task (``plants.batch_env.make_task``:
the batched task training runs, controller and augmentations included) with the float network
in the loop; every tick of every robot is one sample of the network's input (before its input
stage), and a robot whose episode ends starts a new one, so the samples cover starts, recoveries
and the steady state. Random inputs are not used: their ranges are not the plant's.
"""
from __future__ import annotations

import numpy as np
import torch

from export.errors import ExportError
from export.network import Network
from plants.batch_env import make_task
from plants.system import System


def rollout_observations(system: System, group: str, net: Network, n_robots: int = 16,
                         n_ticks: int = 256, seed: int = 0) -> np.ndarray:
    """(n_robots * n_ticks, net.n_in) float32 network inputs of seeded rollouts."""
    if n_robots < 1 or n_ticks < 1:
        raise ExportError(f"calibration needs at least one robot and one tick "
                          f"(got {n_robots} x {n_ticks})")
    task = make_task(system, n_robots, group, seed=seed, nthread=1, noise=False)
    task.reset()
    first = task.observe()
    if first.shape[1] != net.n_in:
        raise ExportError(f"the network takes {net.n_in} inputs but the {system.name} task with "
                          f"augmentation group {group!r} observes {first.shape[1]}")
    mlp = net.to_torch().float().eval()
    samples = []
    with torch.no_grad():
        for _ in range(n_ticks):
            obs = task.observe().astype(np.float32)
            samples.append(obs)
            action = mlp(torch.as_tensor(obs)).numpy().astype(np.float64)
            _, term, trunc, _ = task.step(action)
            done = np.flatnonzero(np.asarray(term) | np.asarray(trunc))
            if len(done):
                task.reset(done)
    return np.concatenate(samples)
