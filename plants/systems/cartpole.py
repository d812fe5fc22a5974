"""The cart-pole of SPEC.md: plant, task, rewards, success metrics and augmentations.

State is [x, theta, x_dot, theta_dot] with theta = 0 upright; the observation appends the
previous action. Noise is added in physical units to the measured state (before scaling and
before the augmentations, which see only the noisy state).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import sympy

from plants.augment import Augmentation
from plants.link import ActionSignal, Link, StateFrame, StateSignal
from plants.system import System, TaskParams, wrap_angle

M_CART = 1.0  # kg
M_POLE = 1.0  # kg, point mass at the pole's end
POLE_LENGTH = 0.5  # m
GRAVITY = 9.81  # m/s^2
FORCE_LIMIT = 4.0  # N
RAIL_LIMIT = 3.0  # m, |x| beyond this terminates
EPISODE_SECONDS = 10.0  # our choice: SPEC leaves it open; a swing-up from hanging takes < 6 s

x, theta, x_dot, theta_dot = sympy.symbols("x theta x_dot theta_dot", real=True)

AUGMENTATIONS = {
    a.name: a
    for a in (
        Augmentation("cos_theta", sympy.cos(theta), 1.0),
        Augmentation("sin_theta", sympy.sin(theta), 1.0),
        Augmentation("theta_dot_sq", theta_dot**2, 0.0002),
        Augmentation("cos_sq_theta", sympy.cos(theta) ** 2, 1.0),
        Augmentation("theta_dot_cubed", theta_dot**3, 0.0045),
    )
}
# Table 3.1 prints 0.0002 for theta_dot^2 and 0.0045 for a row labelled "theta_dot", which is
# already observed. "spec" (SPEC.md, the scales above) reads that row as theta_dot^3. "swapped"
# reads 0.0045 ~ 0.0652^2 and 0.0002 ~ 0.0652^3 (0.0652 is theta_dot's own scale, Table 2.4), so
# theta_dot^2 and theta_dot^3 reach order 1 at the speeds the pole reaches (at 9 rad/s the spec
# reading gives 0.016 and 3.3). Selected per run (TrainConfig.scale_reading), kept in the actor.
SCALE_READINGS = {
    "spec": {},
    "swapped": {"theta_dot_sq": 0.0045, "theta_dot_cubed": 0.0002},
}
AUGMENTATION_GROUPS = {
    "none": (),
    "dynamics": ("cos_theta", "sin_theta", "theta_dot_sq"),  # eq. 3.1
    "controls": ("cos_theta", "cos_sq_theta", "theta_dot_cubed"),  # eq. 3.2
    "both": ("cos_theta", "sin_theta", "theta_dot_sq", "cos_sq_theta", "theta_dot_cubed"),
}


def reward(state: np.ndarray, action: np.ndarray, params: TaskParams) -> np.ndarray:
    """Table 2.5 (and Table 4.1 when coupled), summed per control step."""
    pos, ang, _, ang_vel = state.T
    ang = wrap_angle(ang)
    r_x = 3.0 * np.exp(-pos**2 / 3.0)
    if params.coupled_reward:
        r_x = r_x * np.exp(-ang**2 / params.sigma_switch)
    r_theta = 7.0 * np.exp(-ang**2 / np.pi)
    r_theta_dot = 0.01 * np.exp(-ang_vel**2 / 14.0)
    r_a = 1e-5 * np.exp(-action[:, 0] ** 2 / 4.0)
    return r_x + r_theta + r_theta_dot + r_a


def success(state: np.ndarray) -> dict[str, np.ndarray]:
    """Table 2.3, judged at time-out; the caller fails terminated episodes."""
    pos, ang, _, ang_vel = state.T
    ang = wrap_angle(ang)
    vertical = np.abs(ang) < 0.2 * np.pi
    slow = np.abs(ang_vel) < 0.3 * np.pi
    stable = vertical & slow
    return {
        "pole_stable": stable,
        "pole_vertical": vertical,
        "pole_slow": slow,
        "cart_centered": stable & (np.abs(pos) < 0.3),
    }


def terminated(state: np.ndarray) -> np.ndarray:
    return np.abs(state[:, 0]) > RAIL_LIMIT


CARTPOLE = System(
    name="cartpole",
    mjcf_path=Path(__file__).with_name("cartpole.xml"),
    state_names=("x", "theta", "x_dot", "theta_dot"),
    state_symbols=(x, theta, x_dot, theta_dot),
    qpos_index=(0, 1),
    angle_state=(False, True, False, False),
    obs_scales=np.array([0.33, 0.318, 0.224, 0.0652, 1.0]),  # Table 2.4
    obs_noise=np.array([0.001, 0.001, 0.01, 0.01, 0.0]),  # Table 2.6
    init_low=np.array([-2.5, -np.pi, -0.1, -0.1]),  # Table 2.7
    init_high=np.array([2.5, np.pi, 0.1, 0.1]),
    action_scale=np.array([FORCE_LIMIT]),
    control_substeps=2,  # 120 Hz physics, 60 Hz control
    reward=reward,
    success=success,
    success_metrics=("pole_stable", "pole_vertical", "pole_slow", "cart_centered"),
    terminated=terminated,
    augmentations=AUGMENTATIONS,
    augmentation_groups=AUGMENTATION_GROUPS,
    default_episode_seconds=EPISODE_SECONDS,
    extras={"m_cart": M_CART, "m_pole": M_POLE, "pole_length": POLE_LENGTH,
            "gravity": GRAVITY, "rail_limit": RAIL_LIMIT},
    action_names=("force",),
    units={"x": "m", "x_dot": "m/s", "theta_dot": "rad/s", "force": "N"},
    # the CAN link's signals (firmware.gen_link renders the DBC, firmware/tinypolicy.dbc); the
    # watchdog: three control periods at 60 Hz, 50 ms
    link=Link(
        state=(StateSignal(-4, 4, "m", "Cart position."),
               StateSignal(-4, 4, "rad", "Pole angle, 0 = upright, sent wrapped to [-pi, pi)."),
               StateSignal(-20, 20, "m/s", "Cart velocity."),
               StateSignal(-100, 100, "rad/s", "Pole angular velocity.")),
        actions=(ActionSignal("FORCE", "N", "Force on the cart"),),
        state_frames=(StateFrame("SIM_STATE_POS", "Measured positions."),
                      StateFrame("SIM_STATE_VEL", "Measured velocities.")),
        state_frame_comments=(
            "Measured positions. Resolution 2^-16 (exactly representable in float32 and float64, "
            "so the firmware's decoded value equals the simulator's bit for bit). The raw value "
            "-8388608 (0x800000) means not available / non-finite.",
            "Measured velocities. Resolution 2^-16; raw -8388608 (0x800000) means not available "
            "/ non-finite."),
        watchdog_periods=3),
)


def analytic_accelerations(state: np.ndarray, force: np.ndarray) -> np.ndarray:
    """[x_ddot, theta_ddot] from SPEC.md's equations of motion, solved as a 2x2 system."""
    _, ang, _, ang_vel = state.T
    c, s = np.cos(ang), np.sin(ang)
    m, l, g = M_POLE, POLE_LENGTH, GRAVITY
    # [[mc+mp, -mp l c], [-c, l]] [xdd, thdd] = [u - mp l thd^2 s, g s]
    a11, a12, a21, a22 = M_CART + m, -m * l * c, -c, l
    b1, b2 = force - m * l * ang_vel**2 * s, g * s
    det = a11 * a22 - a12 * a21
    return np.stack([(b1 * a22 - a12 * b2) / det, (a11 * b2 - a21 * b1) / det], axis=-1)

SYSTEM = CARTPOLE
"""the registry's entry point (plants.systems finds every module that defines SYSTEM)"""

