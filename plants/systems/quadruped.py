"""The Mini Cheetah jump of the thesis (section 2.2.2): jump to a commanded height and land.

Plant: ``quadruped.xml`` (sources of every number in its header). Task, as Tables 2.8-2.12 and
eq. 2.8-2.11 give it; each choice where the thesis is ambiguous is written beside its definition
and marked "choice:". Legs and joints are ordered FR, FL, HR, HL x (ab/ad, hip, knee).

Measured state (the controller's inputs, what firmware receives each 100 Hz tick), 51 entries:
  z, V (3, body frame), Omega (3, body frame), g (3, projected gravity), z_cmd (the operator's
  command), q (12), q_dot (12), tau (12: the joints' torques as the motor controllers report
  them), contact (4: 1 for a foot on the ground, from the feet's contact sensing or the state
  estimator; the state machine of figure 2-3 needs it).
The controller (``JumpController``: what runs on the robot between the sensors and the motor
controllers) keeps q_prev, the action history, the filter, the phase and the nominal pose.
Observation (eq. 2.8), 85 entries, scaled and noised per Table 2.8:
  z, V, Omega, g, z_cmd, q, q_dot, q_nom, a_{t-1}, a_{t-2}, a_ave, sin(phi), cos(phi).
Augmentations (Table 3.2, 88 entries): functions of the noisy q, q_prev and tau only.
"""
from __future__ import annotations

import re
from pathlib import Path

import mujoco
import numpy as np
import sympy

from common.templates import render
from plants.augment import (RUNTIME_SINCOS, Augmentation, numpy_function, render_c,
                            runtime_math, select)
from plants.batch_env import BatchedTask
from plants.legged import jacobian, site_position, static_force_sq
from plants.link import Link
from plants.system import System, TaskParams

MJCF = Path(__file__).with_name("quadruped.xml")
LEGS = ("FR", "FL", "HR", "HL")
JOINT_TYPES = ("haa", "hfe", "kfe")
JOINTS = tuple(f"{leg}_{j}" for leg in LEGS for j in JOINT_TYPES)
N_J = len(JOINTS)

Q_DEFAULT = np.tile([0.0, -0.785398, 1.596976], 4)
"""default (standing) pose, rad: mit-biomimetics/ORCAgym mini_cheetah_config.py"""
CONTROL_SUBSTEPS = 5  # 500 Hz physics, 100 Hz policy
CONTROL_DT = 0.01
ACTION_SCALE = 0.25  # sigma_a, Table 2.9
ACTION_BOUND = 4.0
"""choice: actions are clipped to [-4, 4], +-1 rad after the 0.25 scale. The thesis gives no
clip; the lab's ORCAgym (mini_cheetah_config.py) uses clip_actions = 1000. Within [-1, 1]
(+-0.25 rad) the best open-loop apex we found was 0.80 m and every such try fell (NOTES.md)"""
LPF_ALPHA = 0.85  # Table 2.9, eq. 2.9
KP, KD = 20.0, 0.5  # Table 2.9 (in the MJCF's position actuators, eq. 2.10)
Z_CMD_RANGE = (0.5, 0.9)  # m, section 2.2.2
EPISODE_SECONDS = 10.0
"""choice: the thesis gives no episode length; 10 s as the lab's ORCAgym (episode_length_s),
room for several jumps and for the 100-step (1 s) windows of Table 2.11 after one"""

# -- the nominal-pose state machine (figure 2-3) -------------------------------------------------
SKETCH_PERIOD = 0.5
"""choice: s per crouch-and-push cycle of the jump sketch (the thesis gives none)"""
SKETCH_AMPLITUDE = np.tile([0.0, -0.4, 0.8], 4)
"""choice: rad added to the default pose times sin(phi): the knee folds by up to 0.8 rad and the
hip follows by half of it, which keeps the foot under the hip (crouch for 0 < phi < pi, push for
pi < phi < 2 pi); the leg then spans 0.15-0.37 m below the hip, against 0.28 m standing"""
SKETCH_GAIN_APEX = (0.39, 0.55, 0.72, 0.92)
SKETCH_GAIN = (0.5, 1.0, 1.5, 2.0)
"""choice: the sketch's amplitude is scaled per robot by the commanded height, interpolating
(clamped at the ends) the measured open-loop mapping: the sketch alone at amplitude x0.5 / 1 /
1.5 / 2 gives a first-hop apex of 0.39 / 0.55 / 0.72 / 0.92 m (NOTES.md). The thesis's sketch
has no amplitude; with one for every command no probe tracked the command (slope ~0)"""


def sketch_gain(z_cmd: np.ndarray) -> np.ndarray:
    """The sketch amplitude's factor for commanded heights ``z_cmd`` (n,): piecewise linear
    through (SKETCH_GAIN_APEX, SKETCH_GAIN), constant beyond the ends (the C computes the same
    segments, ``controller_c``)."""
    return np.interp(z_cmd, SKETCH_GAIN_APEX, SKETCH_GAIN)


def nominal_pose(phase: np.ndarray, on_ground: np.ndarray, z_cmd: np.ndarray) -> np.ndarray:
    """q_nom (n, 12): on the ground the sketch at ``phase``, its amplitude scaled for the
    command, in the air the default pose."""
    gain = sketch_gain(z_cmd)
    sketch = Q_DEFAULT + (np.sin(phase) * gain)[:, None] * SKETCH_AMPLITUDE
    return np.where(on_ground[:, None], sketch, Q_DEFAULT)


def advance_phase(phase: np.ndarray, on_ground: np.ndarray) -> np.ndarray:
    """On the ground phi advances one control step of the sketch (wrapping at 2 pi); in the air
    it resets to 0 (figure 2-3)."""
    nxt = np.mod(phase + 2 * np.pi * CONTROL_DT / SKETCH_PERIOD, 2 * np.pi)
    return np.where(on_ground, nxt, 0.0)


# -- observation: Table 2.8 ----------------------------------------------------------------------
def _rep(v, n):
    return [v] * n


OBS_NAMES = (("z",) + tuple(f"v_{a}" for a in "xyz") + tuple(f"w_{a}" for a in "xyz")
             + tuple(f"g_{a}" for a in "xyz") + ("z_cmd",) + tuple(f"q_{j}" for j in JOINTS)
             + tuple(f"qd_{j}" for j in JOINTS) + tuple(f"qnom_{j}" for j in JOINTS)
             + tuple(f"a1_{j}" for j in JOINTS) + tuple(f"a2_{j}" for j in JOINTS)
             + tuple(f"aave_{j}" for j in JOINTS) + ("sin_phase", "cos_phase"))
OBS_SCALES = np.array([0.33] + _rep(0.33, 3) + _rep(0.058, 3) + _rep(1.0, 3) + [1.0]
                      + _rep(0.318, 12) + _rep(0.01, 12) + _rep(0.318, 12) + _rep(0.25, 36)
                      + _rep(1.0, 2))
OBS_NOISE = np.array([0.1] + _rep(0.1, 3) + _rep(0.2, 3) + _rep(0.05, 3) + [0.0]
                     + _rep(0.001, 12) + _rep(0.01, 12) + _rep(0.0, 12 + 36 + 2))

STATE_NAMES = (OBS_NAMES[:11] + tuple(f"q_{j}" for j in JOINTS) + tuple(f"qd_{j}" for j in JOINTS)
               + tuple(f"tau_{j}" for j in JOINTS) + tuple(f"contact_{leg}" for leg in LEGS))
STATE_NOISE = np.concatenate([OBS_NOISE[:35], np.zeros(12 + 4)])
"""noise on the measured state, Table 2.8's. choice: tau (the motor controllers' reply) and the
contact flags get none: Table 2.8 has no row for them"""
Z_CMD, Q0, QD0, TAU0, CONTACT0 = 10, 11, 23, 35, 47  # offsets in the measured state
N_STATE = len(STATE_NAMES)
QP0 = N_STATE  # q_prev follows the measured state in the augmentations' input
AUG_INPUT_NAMES = STATE_NAMES + tuple(f"qprev_{j}" for j in JOINTS)
"""the augmentations' input: the (noisy) measured state, then q_prev, the noisy q the policy saw
one tick earlier (so r_{t-1} is FK of what the policy saw then)"""

STATE_SYMBOLS = tuple(sympy.Symbol(n, real=True) for n in STATE_NAMES)
AUG_SYMBOLS = STATE_SYMBOLS + tuple(sympy.Symbol(n, real=True) for n in AUG_INPUT_NAMES[N_STATE:])
_Q = AUG_SYMBOLS[Q0:Q0 + N_J]
_QP = AUG_SYMBOLS[QP0:QP0 + N_J]
_TAU = AUG_SYMBOLS[TAU0:TAU0 + N_J]


# -- augmentations: Table 3.2 --------------------------------------------------------------------
GRF_MAX = 300.0
"""N: choice: the static force estimate saturates smoothly at 300 N per foot (plants.legged.
static_force_sq), so its scaled input stays below 300^2 x 1e-3 = 90 for every state. Unbounded,
it divides by det(J)^2 + 1e-8 and reached 4,060 under the initial policy (p99.9 ~800), which
drove the first PPO update's KL to 1.7 against the 0.01 target (issue 23). 300 N is ~3.4 times
the robot's weight on one foot: standing (~22 N) reads 0.5% low, a 150 N push-off 20% low"""
def _augmentations() -> dict[str, Augmentation]:
    model = mujoco.MjModel.from_xml_path(str(MJCF))
    augs: list[Augmentation] = []
    augs += [Augmentation(f"sin_q_{j}", sympy.sin(s), 1.0) for j, s in zip(JOINTS, _Q)]
    augs += [Augmentation(f"cos_q_{j}", sympy.cos(s), 1.0) for j, s in zip(JOINTS, _Q)]
    fk, fk_prev, grf, jac = [], [], [], []
    for i, leg in enumerate(LEGS):
        q_leg, qp_leg = _Q[3 * i:3 * i + 3], _QP[3 * i:3 * i + 3]
        names = JOINTS[3 * i:3 * i + 3]
        pos = site_position(model, f"{leg}_foot", "base", dict(zip(names, q_leg)))
        pos_prev = pos.xreplace(dict(zip(q_leg, qp_leg)))
        jl = jacobian(pos, q_leg)
        fk += [Augmentation(f"foot_{leg}_{a}", pos[k], 0.609) for k, a in enumerate("xyz")]
        fk_prev += [Augmentation(f"foot_prev_{leg}_{a}", pos_prev[k], 0.609)
                    for k, a in enumerate("xyz")]
        grf.append(Augmentation(f"grf_sq_{leg}",
                                static_force_sq(jl, _TAU[3 * i:3 * i + 3], GRF_MAX), 1e-3))
        jac += [Augmentation(f"jac_{leg}_{r}{c}", jl[r, c], 1.0)
                for r in range(3) for c in range(3)]
    return {a.name: a for a in augs + fk + fk_prev + grf + jac}


AUGMENTATIONS = _augmentations()
_SINCOS = tuple(n for n in AUGMENTATIONS if n.startswith(("sin_q", "cos_q")))
_FK = tuple(n for n in AUGMENTATIONS if n.startswith("foot_") and "prev" not in n)
_FK_PREV = tuple(n for n in AUGMENTATIONS if n.startswith("foot_prev"))
_GRF = tuple(n for n in AUGMENTATIONS if n.startswith("grf_sq"))
_JAC = tuple(n for n in AUGMENTATIONS if n.startswith("jac_"))
AUGMENTATION_GROUPS = {
    "none": (),
    "kinematics": _SINCOS + _FK + _FK_PREV,  # eq. 3.3
    "contact": _SINCOS + _GRF + _JAC,  # eq. 3.4
    "both": _SINCOS + _FK + _FK_PREV + _GRF + _JAC,  # Table 3.2, 88 entries
}

# -- rewards: Table 2.10 (eq. 2.11) --------------------------------------------------------------
W_TERM = -1.0
W_LINVEL, S_LINVEL = 5.0, 0.25
W_ANGVEL, S_ANGVEL = 5.0, 0.25
W_ORIENT, S_ORIENT = 10.0, 0.25
W_TAU = -5e-7
W_NOSLIP, S_NOSLIP = 0.5, 0.25
W_RATE = -0.001
W_RATE2 = -0.001
W_JUMP, S_JUMP = 10.0, 0.25
W_POSE, S_POSE = 2.0, 0.318
W_APEX, S_APEX = 2000.0, 0.05
"""choice, not the thesis's: once per flight, at the first step in flight after a touchdown with
|V_z| < 0.1 m/s (the apex of Table 2.11), add W_APEX exp(-((z - z_cmd) / S_APEX)^2). Table 2.10's
r_jump is dense: read as exp(-(z - z_cmd)^2 / 0.25) it changes by < 1 per step (of ~50) between
hop heights for a 0.5 m command, and for 0.7 m it slightly prefers 0.9 m, so it does not
discriminate heights (NOTES.md). Given to every arm alike"""


def apex_reward(z: np.ndarray, z_cmd: np.ndarray, at_apex: np.ndarray) -> np.ndarray:
    """The once-per-flight apex term (W_APEX) for robots ``at_apex`` (their first apex since the
    last touchdown), 0 for the rest."""
    return np.where(at_apex, W_APEX * np.exp(-((z - z_cmd) / S_APEX) ** 2), 0.0)


def reward_terms(v_body, w_body, euler, tau, foot_step_sq, foot_contact, target, target_1,
                 target_2, z, z_cmd, q, q_nom, terminated) -> dict[str, np.ndarray]:
    """Each term of eq. 2.11 per simulation. ``target*`` are the policy's joint-target offsets
    sigma_a * a at t, t-1, t-2.

    choice (r_a, r_a2): the thesis calls a_t "the joint targets q_des (equivalently a_t)", so the
    rate penalties act on the offsets sigma_a * a in rad, not on the raw network outputs.
    choice (r_a2): the second difference a_t - 2 a_{t-1} + a_{t-2}; the thesis prints
    "+ 2 a_{t-2}", which is no difference at all (constant actions would be penalised). It is
    squared, then divided by dt^2 once, as the lab's public code does (mit-biomimetics/ORCAgym,
    legged_robot.py ``_reward_action_rate2``); as printed, ((...)/dt^2)^2 is -2.3e5 per step at
    the initial action std 1 (measured), four orders above every other term together, which
    leaves PPO nothing to learn but to stop exploring.
    choice (r_Theta): Theta is roll, pitch, yaw (ZYX Euler angles of the base).
    choice (r_noslip): r_i is the foot's world position; the term counts feet in contact only."""
    return {
        "term": W_TERM * terminated,
        "linvel": W_LINVEL * np.exp(-v_body[:, :2] ** 2 / S_LINVEL).sum(1),
        "angvel": W_ANGVEL * np.exp(-w_body ** 2 / S_ANGVEL).sum(1),
        "orient": W_ORIENT * np.exp(-euler ** 2 / S_ORIENT).sum(1),
        "tau": W_TAU * (tau ** 2).sum(1),
        "noslip": W_NOSLIP * (foot_contact * np.exp(-foot_step_sq / S_NOSLIP)).sum(1),
        "rate": W_RATE * (((target - target_1) / CONTROL_DT) ** 2).sum(1),
        "rate2": W_RATE2 * ((target - 2 * target_1 + target_2) ** 2 / CONTROL_DT ** 2).sum(1),
        "jump": W_JUMP * np.exp(-(z - z_cmd) ** 2 / S_JUMP),
        "pose": W_POSE * np.exp(-(q - q_nom) ** 2 / S_POSE).sum(1),
    }


# -- success: Table 2.11 -------------------------------------------------------------------------
T_Z = 0.05  # m
T_VZ = 0.1  # m/s
T_G = 0.2
T_V = 0.25
T_W = 0.25 * np.pi
WINDOW = 100  # control steps
SUCCESS_METRICS = ("accurate_jump", "height_reached", "jump_apex", "upright", "lin_vel", "ang_vel")
METRIC_HELP = {
    "accurate_jump": "height reached at a jump apex, at some step (Table 2.11)",
    "height_reached": "|z - z_cmd| < 5 cm at some step",
    "jump_apex": "|V_z| < 0.1 m/s in flight, after a touchdown, at some step",
    "upright": "mean |g_xy|^2 < 0.2 over the last 100 steps",
    "lin_vel": "mean |V_xy|^2 < 0.25 over the last 100 steps",
    "ang_vel": "mean |Omega|^2 < 0.25 pi over the last 100 steps",
    "apex_error": "|z at the episode's highest apex - z_cmd| (m), episodes with an apex",
    "apex_slope": "slope of the highest apex against z_cmd over an evaluation's episodes",
}
ERROR_METRICS = ("apex_error",)
SUMMARY_METRICS = ("apex_slope",)


def apex_slope(apex_z: np.ndarray, z_cmd: np.ndarray) -> float:
    """Least-squares slope of the highest apex against the commanded height over the episodes
    that had an apex (the apex error's): 1 tracks the command, 0 is a fixed hop; NaN with fewer
    than 3 such episodes."""
    ok = np.isfinite(apex_z)
    if ok.sum() < 3 or np.ptp(z_cmd[ok]) == 0:
        return float("nan")
    return float(np.polyfit(z_cmd[ok], apex_z[ok], 1)[0])
"""choice: the apex error is taken at the highest apex (in flight, |V_z| < 0.1 m/s) after the
first touchdown (robots start in the air, at rest: that is no jump) and before any
termination, over every episode that had one (a jump that then falls still shows its height);
Table 2.11's flags say whether the height was hit, this says by how much it was missed.
The highest of an episode's ~11 jumps is an order statistic: it sits above the typical jump by
the hop-to-hop spread, so it flatters a policy that undershoots (augmented seed 3: every jump
3.3 cm low in the median, highest apex 1.7 cm off) and penalises one on target (seed 0: +0.6 cm,
highest 3.9 cm). The per-jump figures (``final_episodes``: each flight's first apex after a
touchdown, before any termination; its mean apex and mean |apex - z_cmd| per episode) say how
well the typical jump hits its height; reports print both"""
"""choices: "jump apex" counts only in flight (standing still has V_z = 0 too); "upright" takes
the horizontal part of g (|g|^2 is 1 whatever the attitude); "linear velocity" takes the
horizontal part of V (the task is to jump repeatedly, so V_z is the behaviour itself)"""

# -- domain randomisation: Table 2.12 ------------------------------------------------------------
INIT_Z_LOW = 0.39  # m; the upper bound is z_cmd - T_z
INIT_VZ = 0.05  # m/s
INIT_Q_LOW = np.tile([-0.05, -0.85, -1.45], 4)
INIT_Q_HIGH = np.tile([0.05, 0.65, 1.72], 4)
"""offsets from the default pose, as Table 2.12 prints them; choice: the result is clipped to the
joint ranges (default + 1.72 would fold the knee past its 2.7 rad limit)"""
FRICTION_RANGE = (0.75, 1.05)
PUSH_EVERY_S, PUSH_MAX = 2.0, 1.0
"""choice: every 2 s each of V_x, V_y gets an impulse uniform in +-1 m/s"""
# choice: "Base Mass 2.0 to 2.0" is read as no mass randomisation (a range of zero width).


def projected_gravity(quat: np.ndarray) -> np.ndarray:
    """World (0, 0, -1) in the body frame, from MuJoCo quaternions (w, x, y, z) (n, 4)."""
    w, x, y, z = quat.T
    return -np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], 1)


def rotate_to_body(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^T v for body orientations ``quat`` (n, 4), world vectors v (n, 3)."""
    w, u = quat[:, :1], -quat[:, 1:]  # the conjugate rotates world -> body
    t = 2 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def euler_zyx(quat: np.ndarray) -> np.ndarray:
    w, x, y, z = quat.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], 1)


class JumpController:
    """What runs on the robot at 100 Hz between the sensors and the motor controllers, for n
    robots at once: each tick, ``observe`` updates the nominal-pose state machine from the feet's
    contacts (figure 2-3) and assembles the policy's input (eq. 2.8 scaled by Table 2.8, then
    Table 3.2's augmentations), and ``targets`` filters the policy's action (eq. 2.9) into the
    motor controllers' position targets (eq. 2.10: q_nom + sigma_a a_ave). Training runs this
    same code on noisy measurements; firmware runs it on real ones."""

    def __init__(self, system: System, augmentation_group: str, n: int):
        self.system, self.group, self.n = system, augmentation_group, n
        self.augmentations = select(system.augmentations, system.augmentation_groups,
                                    augmentation_group)
        self._augment = numpy_function(AUG_SYMBOLS, self.augmentations)
        self.phase = np.zeros(n)
        self.on_ground = np.zeros(n, dtype=bool)
        self.q_nom = np.tile(Q_DEFAULT, (n, 1))
        self.q_prev = np.tile(Q_DEFAULT, (n, 1))
        self.a1, self.a2, self.a_ave = (np.zeros((n, N_J)) for _ in range(3))

    @property
    def dim(self) -> int:
        return len(OBS_NAMES) + len(self.augmentations)

    def reset(self, ids: np.ndarray, q: np.ndarray) -> None:
        """Start of an episode (the robot switched on): phase 0, default pose, no actions yet;
        q_prev is the joints' first reading."""
        self.phase[ids], self.on_ground[ids] = 0.0, False
        self.q_nom[ids], self.q_prev[ids] = Q_DEFAULT, q
        for a in (self.a1, self.a2, self.a_ave):
            a[ids] = 0.0

    def observe(self, measured: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """One tick's first half for robots ``ids``: measured state (len(ids), 51) -> policy
        input (len(ids), dim)."""
        on_ground = measured[:, CONTACT0:CONTACT0 + 4].max(1) > 0.5
        self.phase[ids] = advance_phase(self.phase[ids], on_ground)
        self.on_ground[ids] = on_ground
        self.q_nom[ids] = nominal_pose(self.phase[ids], on_ground, measured[:, Z_CMD])
        aug_in = np.concatenate([measured, self.q_prev[ids]], 1)
        self.q_prev[ids] = measured[:, Q0:Q0 + N_J]
        phase = self.phase[ids]
        raw = np.concatenate([measured[:, :Q0 + 2 * N_J], self.q_nom[ids], self.a1[ids],
                              self.a2[ids], self.a_ave[ids], np.sin(phase)[:, None],
                              np.cos(phase)[:, None]], 1)
        return np.concatenate([raw * OBS_SCALES, self._augment(aug_in)], 1).astype(np.float32)

    def targets(self, action: np.ndarray) -> np.ndarray:
        """One tick's second half for all robots: actions (n, 12), clipped to +-ACTION_BOUND ->
        joint position targets (n, 12); the filter and the action history advance."""
        a = np.clip(action, -ACTION_BOUND, ACTION_BOUND)
        self.a_ave = LPF_ALPHA * a + (1 - LPF_ALPHA) * self.a_ave  # eq. 2.9
        self.a2, self.a1 = self.a1, a
        return self.q_nom + ACTION_SCALE * self.a_ave  # eq. 2.10's target


class JumpControllerC32:
    """``JumpController`` as ``controller_c``'s C computes it, bit for bit: the same
    interface, every value float32 and every operation the C's in the C's order, the
    augmentations run from the C's own expressions and ``tp_sincosf`` mirrored
    (plants/c_float32.py). For a reference that must equal the C exactly (the int8 tier of
    the SIL: an int8 input within a hair of a rounding tie rounds as the C's does); training
    and the float tiers run ``JumpController``."""

    def __init__(self, system: System, augmentation_group: str, n: int):
        from plants import c_float32

        self.system, self.group, self.n = system, augmentation_group, n
        augs, self._used, sincos, temps, outs = _augmentations_c(augmentation_group)
        self._n_aug = len(outs)
        self._augment = c_float32.statements(
            sincos, list(temps) + [(f"_out{k}", e) for k, e in enumerate(outs)])
        self._sincosf = c_float32.sincosf
        f = np.float32
        self.phase = np.zeros(n, f)
        self.on_ground = np.zeros(n, dtype=bool)
        self.q_nom = np.tile(_C32["q_default"], (n, 1))
        self.q_prev = np.tile(_C32["q_default"], (n, 1))
        self.a1, self.a2, self.a_ave = (np.zeros((n, N_J), f) for _ in range(3))

    @property
    def dim(self) -> int:
        return len(OBS_NAMES) + self._n_aug

    def reset(self, ids: np.ndarray, q: np.ndarray) -> None:
        """``<p>_reset``: phase 0, default pose, no actions; q_prev the first reading."""
        self.phase[ids], self.on_ground[ids] = 0.0, False
        self.q_nom[ids], self.q_prev[ids] = _C32["q_default"], np.asarray(q, np.float32)
        for a in (self.a1, self.a2, self.a_ave):
            a[ids] = 0.0

    def observe(self, measured: np.ndarray, ids: np.ndarray) -> np.ndarray:
        """``<p>_observe`` on the float32 of ``measured`` (len(ids), 51)."""
        k = _C32
        m = np.asarray(measured, dtype=np.float32)
        n = len(m)
        ns = self._augment({f"in{i}": m[:, i] if i < N_STATE else self.q_prev[ids, i - N_STATE]
                            for i in self._used})
        aug = [np.broadcast_to(np.asarray(ns[f"_out{i}"], np.float32), (n,))
               for i in range(self._n_aug)]
        on_ground = (m[:, CONTACT0:CONTACT0 + 4] > k["half"]).any(1)
        ph = self.phase[ids] + k["phase_step"]
        ph = np.where(ph >= k["two_pi"], ph - k["two_pi"], ph)
        phase = np.where(on_ground, ph, np.float32(0.0))
        s, co = self._sincosf(phase)
        gain = s * _sketch_gain_c32(m[:, Z_CMD])
        q_nom = np.where(on_ground[:, None], k["q_default"] + gain[:, None] * k["sketch"],
                         k["q_default"])
        raw = np.concatenate([m[:, :Q0 + 2 * N_J], q_nom, self.a1[ids], self.a2[ids],
                              self.a_ave[ids], s[:, None], co[:, None]], 1)
        self.phase[ids], self.on_ground[ids], self.q_nom[ids] = phase, on_ground, q_nom
        self.q_prev[ids] = m[:, Q0:Q0 + N_J]
        return np.concatenate([raw * k["obs_scale"]] + [a[:, None] for a in aug], 1)

    def targets(self, action: np.ndarray) -> np.ndarray:
        """``<p>_output`` for all robots: the float32 joint targets (n, 12)."""
        k = _C32
        a = np.asarray(action, dtype=np.float32)
        a = np.where(a > k["bound"], k["bound"], np.where(a < -k["bound"], -k["bound"], a))
        self.a_ave = k["alpha"] * a + k["beta"] * self.a_ave
        self.a2, self.a1 = self.a1, a
        return self.q_nom + k["action_scale"] * self.a_ave


_C32 = {n: np.float32(v) if np.ndim(v) == 0 else np.asarray(v, np.float32) for n, v in {
    "q_default": Q_DEFAULT, "sketch": SKETCH_AMPLITUDE, "obs_scale": OBS_SCALES, "half": 0.5,
    "phase_step": 2 * np.pi * CONTROL_DT / SKETCH_PERIOD, "two_pi": 2 * np.pi,
    "bound": ACTION_BOUND, "alpha": LPF_ALPHA, "beta": 1 - LPF_ALPHA,
    "action_scale": ACTION_SCALE}.items()}
"""controller_c's constants as its C literals give them (each rounded once to float32)"""


def _sketch_gain_segments():
    """sketch_gain's if-chain as the C has it: (upper bound, inclusive?, g, x, slope) per
    branch, the slope None for a constant; the last branch has no bound."""
    x, g = SKETCH_GAIN_APEX, SKETCH_GAIN
    out = [(x[0], True, g[0], None, None)]
    out += [(x[k + 1], False, g[k], x[k], (g[k + 1] - g[k]) / (x[k + 1] - x[k]))
            for k in range(len(x) - 1)]
    return out + [(None, False, g[-1], None, None)]


def _sketch_gain_c32(z_cmd: np.ndarray) -> np.ndarray:
    """``<p>_sketch_gain`` in float32."""
    f = np.float32
    out = np.zeros(z_cmd.shape, f)
    todo = np.ones(z_cmd.shape, dtype=bool)
    for bound, inclusive, g, x, slope in _sketch_gain_segments():
        hit = todo if bound is None else todo & ((z_cmd <= f(bound)) if inclusive
                                                 else (z_cmd < f(bound)))
        out[hit] = f(g) if slope is None else (f(g) + (z_cmd[hit] - f(x)) * f(slope))
        todo &= ~hit
    return out


def _c_floats(values) -> str:
    return ", ".join(f"{float(np.float32(v))!r}f" for v in np.asarray(values, dtype=np.float64))


def _c_sketch_gain() -> str:
    """The body of ``<p>_sketch_gain``: sketch_gain's segments as float32 C."""
    def c(v):
        return f"{float(np.float32(v))!r}f"

    lines = []
    for bound, inclusive, g, x, slope in _sketch_gain_segments():
        value = c(g) if slope is None else f"{c(g)} + (z_cmd - {c(x)}) * {c(slope)}"
        if bound is None:
            lines.append(f"    return {value};")
        else:
            lines += [f"    if (z_cmd {'<=' if inclusive else '<'} {c(bound)}) {{",
                      f"        return {value};", "    }"]
    return "\n".join(lines)


RUNTIME_MATH = {"sinf": "tp_sinf", "cosf": "tp_cosf"}
"""libm's functions in the rendered augmentations -> the export runtime's"""


def _augmentations_c(augmentation_group: str):
    """(augmentations, the inputs ``in<k>`` they read, the runtime's sincos statements, the
    temporaries (name, C expression), the outputs' C expressions) of ``controller_c``'s
    augmentations, which ``JumpControllerC32`` runs in float32 as well."""
    augs = select(AUGMENTATIONS, AUGMENTATION_GROUPS, augmentation_group)
    names = [f"in{k}" for k in range(len(AUG_INPUT_NAMES))]
    r = render_c(AUG_SYMBOLS, names, augs)
    used = sorted({int(m) for _, e in r.temporaries + r.outputs
                   for m in re.findall(r"\bin(\d+)\b", e)})
    sincos, fix = runtime_math([e for _, e in r.temporaries + r.outputs], RUNTIME_MATH)
    return (augs, used, sincos, [(n, fix(e)) for n, e in r.temporaries],
            [fix(e) for _, e in r.outputs])


def controller_c(augmentation_group: str, prefix: str = "jump") -> tuple[str, str]:
    """(``<prefix>.h``, ``<prefix>.c``): ``JumpController`` for one robot in C99 single precision,
    the pre- and post-processing that the export wraps around the network. No heap, no mutable
    globals (the caller owns ``<prefix>_ctx_t``), bounded loops, no libm: sin and cos are the
    export runtime's (``tinypolicy_runtime.h``, copied beside the generated files: one range
    reduction per angle, 2e-7 absolute error for |x| <= pi, 6e-7 for |x| <= 8192,
    export/fastmath.py) and the phase wraps by one exact subtraction (fmod's result for
    0 <= phase + step < 4 pi, which is all the state machine produces).

        void <p>_reset(<p>_ctx_t *c, const float state[<P>_STATE_DIM]);      at switch-on
        void <p>_observe(<p>_ctx_t *c, const float state[...], float obs[<P>_OBS_DIM]);
        void <p>_output(<p>_ctx_t *c, const float action[<P>_ACT_DIM], float out[<P>_OUT_DIM]);

    ``out`` are the motor controllers' joint position targets (rad)."""
    p, P = prefix, prefix.upper()
    augs, used, sincos, temporaries, outputs = _augmentations_c(augmentation_group)
    n_obs = len(OBS_NAMES)
    loads = [f"    const float in{k} = " + (f"state[{k}];" if k < N_STATE else
                                             f"c->q_prev[{k - N_STATE}];") for k in used]
    temps = [f"    {ln}" for ln in sincos] + [f"    const float {n} = {e};"
                                               for n, e in temporaries]
    outs = [f"    obs[{n_obs + k}] = {e}; /* {a.name} */" for k, (e, a) in
            enumerate(zip(outputs, augs))]
    step, two_pi = (float(np.float32(v))
                    for v in (2 * np.pi * CONTROL_DT / SKETCH_PERIOD, 2 * np.pi))
    alpha, beta = float(np.float32(LPF_ALPHA)), float(np.float32(1 - LPF_ALPHA))
    bound = float(np.float32(ACTION_BOUND))
    inputs = "\n".join(f" *   state[{k:2d}] {n}" for k, n in enumerate(STATE_NAMES))
    header = render("plants/quadruped_ctl.h.in", p=p, P=P, inputs=inputs, n_state=N_STATE,
                    obs_dim=n_obs + len(augs), n_j=N_J)
    source = render(
        "plants/quadruped_ctl.c.in", p=p, P=P, q_default=_c_floats(Q_DEFAULT),
        sketch=_c_floats(SKETCH_AMPLITUDE), n_obs=n_obs, obs_scale=_c_floats(OBS_SCALES),
        sketch_gain=_c_sketch_gain(), q0=Q0, loads="\n".join(loads), temps="\n".join(temps),
        contact0=CONTACT0, contact1=CONTACT0 + 1, contact2=CONTACT0 + 2, contact3=CONTACT0 + 3,
        phase_step=repr(step), two_pi=repr(two_pi), sincos=RUNTIME_SINCOS, z_cmd=Z_CMD,
        n_measured=Q0 + 2 * N_J, outs="\n".join(outs), bound=repr(bound), alpha=repr(alpha),
        beta=repr(beta), action_scale=repr(float(np.float32(ACTION_SCALE))))
    return header, source


class JumpTask(BatchedTask):
    """The jump task over ``mujoco.batch``: the robot (physics, PD in the motor controllers,
    commands, pushes, friction per episode, contact termination, rewards, the episode-long
    success metrics) around a ``JumpController`` fed noisy measurements."""

    def __init__(self, system: System, n_envs: int, augmentation_group: str = "both",
                 episode_steps: int | None = None, task: TaskParams = TaskParams(),
                 seed: int = 0, nthread: int = 0, noise: bool = True):
        super().__init__(system, n_envs, augmentation_group, episode_steps, task, seed, nthread,
                         noise)
        self.controller = self.observer
        m = self.model
        self._sensordata = self.batch.bind("sensordata")
        self._xpos = self.batch.bind("site_xpos")
        self._force = self.batch.bind("actuator_force")
        adr = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, i): int(m.sensor_adr[i])
               for i in range(m.nsensor)}
        self._bad = np.array([a for n, a in adr.items() if n.startswith("touch_")])
        self._grf = np.array([adr[f"grf_{leg}"] for leg in LEGS])
        self._feet = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_foot")
                               for leg in LEGS])
        self._floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self._friction = self.batch.expand("geom_friction")
        jr = m.jnt_range[[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in JOINTS]]
        self._q_low, self._q_high = jr[:, 0], jr[:, 1]
        self._push_every = int(round(PUSH_EVERY_S / CONTROL_DT))
        n = n_envs
        self.z_cmd = np.full(n, np.mean(Z_CMD_RANGE))
        self.foot_prev = np.zeros((n, 4, 3))
        self._window = np.zeros((n, 3, WINDOW))
        self._hit = np.zeros((n, 3), dtype=bool)  # height reached, apex, both
        self._apex_z = np.full(n, -np.inf)  # highest apex so far
        self._ended = np.zeros(n, dtype=bool)  # terminated (an evaluation steps on without reset)
        self._landed = np.zeros(n, dtype=bool)  # a foot has touched the ground
        self._apex_due = np.zeros(n, dtype=bool)  # touched down since the last apex reward
        # per jump (a flight's first apex): count, sum z, sum |z - z_cmd|, sum z^2
        self._jumps = np.zeros((n, 4))
        self.last_terms: dict[str, np.ndarray] = {}

    def make_observer(self, augmentation_group: str) -> JumpController:
        return JumpController(self.system, augmentation_group, self.n_envs)

    # -- state -----------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """The true measured state (n, 51); contacts from the last physics substep."""
        qpos, qvel = self._qpos, self._qvel
        quat = qpos[:, 3:7]
        return np.concatenate([
            qpos[:, 2:3], rotate_to_body(quat, qvel[:, 0:3]), qvel[:, 3:6], projected_gravity(quat),
            self.z_cmd[:, None], qpos[:, 7:], qvel[:, 6:], self._force,
            (self._sensordata[:, self._grf] > 0).astype(np.float64)], 1)

    def set_state(self, state, ids=None) -> None:
        raise NotImplementedError("the jump task is set by reset(); it has no flat state to set")

    def sample_initial_state(self, n: int) -> np.ndarray:
        """(n, 1 + 1 + 12) rows of [z_cmd, z, q] from Table 2.12."""
        z_cmd = self.rng.uniform(*Z_CMD_RANGE, n)
        z = self.rng.uniform(INIT_Z_LOW, z_cmd - T_Z)
        q = np.clip(Q_DEFAULT + self.rng.uniform(INIT_Q_LOW, INIT_Q_HIGH, (n, N_J)),
                    self._q_low, self._q_high)
        return np.concatenate([z_cmd[:, None], z[:, None], q], 1)

    def reset(self, ids=None, initial_state=None) -> None:
        ids = np.arange(self.n_envs) if ids is None else np.asarray(ids)
        init = self.sample_initial_state(len(ids)) if initial_state is None else initial_state
        self.z_cmd[ids] = init[:, 0]
        qpos = np.zeros((len(ids), self.model.nq))
        qpos[:, 2], qpos[:, 3], qpos[:, 7:] = init[:, 1], 1.0, init[:, 2:]
        qvel = np.zeros((len(ids), self.model.nv))
        qvel[:, 2] = self.rng.uniform(-INIT_VZ, INIT_VZ, len(ids))
        self._qpos[ids], self._qvel[ids] = qpos, qvel
        self._ctrl[ids] = Q_DEFAULT
        self._friction[ids, self._floor, 0] = self.rng.uniform(*FRICTION_RANGE, len(ids))
        self.batch.forward(ids)
        self.controller.reset(ids, init[:, 2:])
        self.prev_action[ids] = 0.0
        self.foot_prev[ids] = self._xpos[ids][:, self._feet]
        self._window[ids], self._hit[ids] = 0.0, False
        self._apex_z[ids], self._ended[ids], self._landed[ids] = -np.inf, False, False
        self._apex_due[ids], self._jumps[ids] = False, 0.0
        self.t[ids] = 0
        self.returns[ids] = 0.0

    def observe(self, ids=None) -> np.ndarray:
        """The controller's tick on noisy measurements (call once per control step)."""
        ids = np.arange(self.n_envs) if ids is None else np.asarray(ids)
        measured = self.state()[ids]
        if self.noise:
            measured = measured + self.rng.uniform(-1, 1, measured.shape) * STATE_NOISE
        return self.controller.observe(measured, ids)

    # -- stepping --------------------------------------------------------------------------
    def step(self, action: np.ndarray):
        ctl = self.controller
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.n_envs, N_J), -ACTION_BOUND,
                    ACTION_BOUND)
        a1, a2, q_nom = ctl.a1, ctl.a2, ctl.q_nom.copy()
        self._ctrl[:] = ctl.targets(a)
        pushed = (self.t > 0) & (self.t % self._push_every == 0)
        if pushed.any():
            ids = np.flatnonzero(pushed)
            self._qvel[ids, 0:2] += self.rng.uniform(-PUSH_MAX, PUSH_MAX, (len(ids), 2))
        self.batch.step(nstep=self.system.control_substeps)
        qpos, qvel = self._qpos, self._qvel
        quat = qpos[:, 3:7]
        sens = self._sensordata
        foot_contact = sens[:, self._grf] > 0
        bad = (sens[:, self._bad] > 0).any(1)
        feet = self._xpos[:, self._feet]
        v_body = rotate_to_body(quat, qvel[:, 0:3])
        g = projected_gravity(quat)
        terminated = bad | ~np.isfinite(qpos).all(1) | ~np.isfinite(qvel).all(1)
        terms = reward_terms(
            v_body, qvel[:, 3:6], euler_zyx(quat), self._force,
            ((feet - self.foot_prev) ** 2).sum(2), foot_contact, ACTION_SCALE * a,
            ACTION_SCALE * a1, ACTION_SCALE * a2, qpos[:, 2], self.z_cmd, qpos[:, 7:], q_nom,
            terminated)
        # bookkeeping of Table 2.11 (judged on the true state). An apex counts only after a
        # touchdown: robots start at rest in the air, and that is no jump
        self._landed |= foot_contact.any(1)
        height = np.abs(qpos[:, 2] - self.z_cmd) < T_Z
        apex = (np.abs(qvel[:, 2]) < T_VZ) & ~foot_contact.any(1) & self._landed
        first_apex = apex & self._apex_due
        self._apex_due = (self._apex_due & ~apex) | foot_contact.any(1)
        terms["apex"] = apex_reward(qpos[:, 2], self.z_cmd, first_apex)
        reward = sum(terms.values())
        self.last_terms = terms
        self._hit |= np.stack([height, apex, height & apex], 1)
        self._ended |= terminated
        jump = first_apex & ~self._ended
        self._jumps[jump] += np.stack([np.ones(jump.sum()), qpos[jump, 2],
                                       np.abs(qpos[jump, 2] - self.z_cmd[jump]),
                                       qpos[jump, 2] ** 2], 1)
        self._apex_z = np.where(apex & self._landed & ~self._ended, np.maximum(self._apex_z, qpos[:, 2]),
                                self._apex_z)
        self._window[np.arange(self.n_envs), :, self.t % WINDOW] = np.stack([
            (g[:, :2] ** 2).sum(1), (v_body[:, :2] ** 2).sum(1), (qvel[:, 3:6] ** 2).sum(1)], 1)
        self.prev_action = a
        self.foot_prev = feet
        self.t += 1
        self.returns += reward
        truncated = (self.t >= self.episode_steps) & ~terminated
        state = self.state()
        self._book(state, terminated, truncated)
        return reward, terminated, truncated, state

    def final_success(self, state: np.ndarray, ids: np.ndarray) -> dict[str, np.ndarray]:
        n = np.minimum(self.t[ids], WINDOW).clip(1)[:, None]
        mean = self._window[ids].sum(2) / n
        return {
            "accurate_jump": self._hit[ids, 2],
            "height_reached": self._hit[ids, 0],
            "jump_apex": self._hit[ids, 1],
            "upright": mean[:, 0] < T_G,
            "lin_vel": mean[:, 1] < T_V,
            "ang_vel": mean[:, 2] < T_W,
        }


    def final_summary(self, ids: np.ndarray) -> dict[str, float]:
        return {"apex_slope": apex_slope(self._apex_z[ids], self.z_cmd[ids])}

    def final_episodes(self, ids: np.ndarray) -> dict[str, np.ndarray]:
        """Per episode: the commanded height, the highest apex (NaN: none), the number of jumps
        and, over its jumps, the mean apex, the mean |apex - z_cmd| (NaN: none) and the
        hop-to-hop scatter, their std (NaN: fewer than 2) (m). The scatter is what sets how far
        the highest apex sits above the typical jump."""
        z = self._apex_z[ids]
        n, sum_z, sum_err, sum_z2 = self._jumps[ids].T
        with np.errstate(invalid="ignore", divide="ignore"):
            jump_z, jump_err = np.where(n > 0, sum_z / n, np.nan), np.where(n > 0, sum_err / n, np.nan)
            var = np.maximum(sum_z2 / n - jump_z ** 2, 0.0)
            jump_std = np.where(n > 1, np.sqrt(var), np.nan)
        return {"z_cmd": self.z_cmd[ids].copy(), "apex_z": np.where(np.isfinite(z), z, np.nan),
                "jumps": n.copy(), "jump_z": jump_z, "jump_error": jump_err, "jump_std": jump_std}

    def final_errors(self, ids: np.ndarray) -> dict[str, np.ndarray]:
        z = self._apex_z[ids]
        return {"apex_error": np.where(np.isfinite(z), np.abs(z - self.z_cmd[ids]), np.nan)}


def _no_success(state: np.ndarray) -> dict[str, np.ndarray]:
    raise NotImplementedError("the jump's success is episode-long: JumpTask.final_success")


def _terminated(state: np.ndarray) -> np.ndarray:
    raise NotImplementedError("the jump terminates on contacts: JumpTask.step")


def _reward(state, action, params) -> np.ndarray:
    raise NotImplementedError("the jump's reward needs the task's history: JumpTask.step")


QUADRUPED = System(
    name="quadruped",
    mjcf_path=MJCF,
    state_names=STATE_NAMES,
    state_symbols=STATE_SYMBOLS,
    qpos_index=(2,) + tuple(range(7, 7 + N_J)),  # z and q (the rest is not qpos)
    angle_state=(False,) * len(STATE_NAMES),  # choice: joint angles are bounded, not wrapped
    obs_scales=OBS_SCALES,  # of the 85 observation entries (OBS_NAMES), not of the state
    obs_noise=OBS_NOISE,
    # init_low/high: rows of JumpTask.sample_initial_state, [z_cmd, z, q]
    init_low=np.concatenate([[Z_CMD_RANGE[0], INIT_Z_LOW], Q_DEFAULT + INIT_Q_LOW]),
    init_high=np.concatenate([[Z_CMD_RANGE[1], Z_CMD_RANGE[1] - T_Z], Q_DEFAULT + INIT_Q_HIGH]),
    action_scale=np.full(N_J, ACTION_SCALE),
    control_substeps=CONTROL_SUBSTEPS,
    reward=_reward,
    success=_no_success,
    success_metrics=SUCCESS_METRICS,
    terminated=_terminated,
    augmentations=AUGMENTATIONS,
    augmentation_groups=AUGMENTATION_GROUPS,
    default_episode_seconds=EPISODE_SECONDS,
    action_bound=ACTION_BOUND,
    extras={"q_default": Q_DEFAULT, "kp": KP, "kd": KD, "lpf_alpha": LPF_ALPHA,
            "legs": LEGS, "joints": JOINTS, "obs_names": OBS_NAMES,
            "aug_input_names": AUG_INPUT_NAMES, "aug_symbols": AUG_SYMBOLS,
            "controller_c32": JumpControllerC32},
    task_class=JumpTask,
    controller_c=controller_c,
    metric_help=METRIC_HELP,
    error_metrics=ERROR_METRICS,
    summary_metrics=SUMMARY_METRICS,
    # the main controller commands the joints' MIT motor controllers, one bus per leg (joint i is
    # motor i % 3 + 1 on bus i // 3) at the training actuators' gains; the watchdog: five control
    # periods at 100 Hz, 50 ms
    link=Link(state=(), actions=(), actuator_protocol="mit", buses=LEGS, joints=JOINTS, kp=KP,
              kd=KD, watchdog_periods=5),
)

SYSTEM = QUADRUPED
"""the registry's entry point"""
