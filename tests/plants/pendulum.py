"""A third plant that lives outside ``plants/``: a torque-limited pendulum held upright.

Used as ``--system tests.plants.pendulum``; the registry finds it by its dotted module path. It
defines only data and a few functions, like any plant: nothing in training, export or the SIL
harness may need to know it exists."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import sympy

from plants.augment import Augmentation
from plants.system import System, wrap_angle

theta, theta_dot = sympy.symbols("theta theta_dot", real=True)

AUGMENTATIONS = {a.name: a for a in (Augmentation("sin_theta", sympy.sin(theta), 1.0),
                                     Augmentation("cos_theta", sympy.cos(theta), 1.0))}


def reward(state, action, params):
    ang = wrap_angle(state[:, 0])
    return np.exp(-ang**2) + 0.1 * np.exp(-state[:, 1] ** 2) - 0.01 * action[:, 0] ** 2


def success(state):
    up = np.abs(wrap_angle(state[:, 0])) < 0.1 * np.pi
    return {"upright": up, "still": up & (np.abs(state[:, 1]) < 0.5)}


SYSTEM = System(
    name=__name__,  # the name the registry finds it by (a dotted module path)
    mjcf_path=Path(__file__).with_name("pendulum.xml"),
    state_names=("theta", "theta_dot"),
    state_symbols=(theta, theta_dot),
    qpos_index=(0,),
    angle_state=(True, False),
    obs_scales=np.array([0.318, 0.1, 1.0]),
    obs_noise=np.array([0.001, 0.01, 0.0]),
    init_low=np.array([-0.3, -0.1]),
    init_high=np.array([0.3, 0.1]),
    action_scale=np.array([2.0]),
    control_substeps=2,
    reward=reward,
    success=success,
    success_metrics=("upright", "still"),
    terminated=lambda state: np.zeros(len(state), dtype=bool),
    augmentations=AUGMENTATIONS,
    augmentation_groups={"none": (), "both": ("sin_theta", "cos_theta")},
    default_episode_seconds=3.0,
    action_names=("torque",),
    units={"theta_dot": "rad/s", "torque": "N m"},
)
