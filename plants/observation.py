"""Observation pipeline shared by the environment, the deployable policy and the SIL harness:
measured state (+ noise) -> wrapped angles -> previous action appended -> scaled -> augmented."""
from __future__ import annotations

from typing import Callable

import numpy as np

from plants.augment import numpy_function, select
from plants.system import System, wrap_angle


class Observer:
    """Builds the policy's input vector for one augmentation group of a system."""

    def __init__(self, system: System, augmentation_group: str):
        self.system = system
        self.group = augmentation_group
        self.augmentations = select(system.augmentations, system.augmentation_groups,
                                    augmentation_group)
        self._augment: Callable[[np.ndarray], np.ndarray] = numpy_function(
            system.state_symbols, self.augmentations)
        self._angles = np.array(system.angle_state)

    @property
    def dim(self) -> int:
        return self.system.n_obs + len(self.augmentations)

    def __call__(self, state: np.ndarray, prev_action: np.ndarray,
                 noise: np.ndarray | None = None) -> np.ndarray:
        """state (n, n_state), prev_action (n, n_act), noise (n, n_obs) in [-1, 1] or None."""
        measured = np.where(self._angles, wrap_angle(state), state)
        raw = np.concatenate([measured, prev_action], axis=-1)
        if noise is not None:
            raw = raw + noise * self.system.obs_noise
        augmented = self._augment(raw[..., : self.system.n_state])
        return np.concatenate([raw * self.system.obs_scales, augmented], axis=-1).astype(np.float32)
