"""The one lockstep loop of the SIL: a plant stage and one controller under test, and the
per-tier metrics.

One episode: the stage brings its plant to the episode's seeded start and switches it on; each
control step the tier is given what the controller measures (the stage's ``sensor`` and its
quantised ``measured`` value, exactly what the firmware decodes from the frames) and answers
with its command (the firmware tiers send the frames and block for the answer with the same
SEQ, failing after a wall-clock limit: long in lockstep, where only the simulator's clock
counts); the stage applies the command and advances physics one control period. Two stages:

- ``PolicyActionPlant`` (a link of policy-action frames, the cartpole): the command is the
  actuator's input itself; the episode ends on termination (a non-finite state too: a failure)
  or after ``episode_steps`` (success judged on the final state, SPEC.md);
- ``sim.sil.actuated.ActuatorStage`` (a link with an actuator protocol, the quadruped): the
  commands go to simulated actuators as protocol frames, which apply their own control law at
  every physics step and answer with their measurements (``plant_link.actuator_protocol``).

Observation noise is off in SIL: the harness checks that the implementations compute the same
thing on the same inputs; noise would only be one more identical input.

A tier: ``name``, ``reset(sensor=None)`` (the sensor state at switch-on),
``act(sensor, measured) -> Answer``, ``close()``, optionally ``end_episode()``; a tier that talks to the actuators itself also ``bind(drive)``,
``start(drive)`` and ``command(drive, targets)`` (sim/sil/motor_firmware.py).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from firmware.codec import quantize_state
from plants.system import System, wrap_angle
from sim.sil.link import SilError


@dataclass
class Answer:
    command: np.ndarray | np.float32
    """the cartpole's force in N (one float32), or the joint targets of an actuated plant"""
    faults: int = 0
    """firmware fault bits (0 for the in-process tiers) or the policy's error code"""


def initial_states(system: System, n: int, seed: int) -> np.ndarray:
    """SPEC's random initial states, the same for every tier given the seed."""
    return np.random.default_rng(seed).uniform(system.init_low, system.init_high,
                                               (n, system.n_state))


class PolicyActionPlant:
    """The stage of a policy-action link: one MuJoCo simulation of a system, stepped by its
    commands, from the seeded ``initials`` (one per episode)."""

    def __init__(self, system: System, initials: np.ndarray):
        self.system, self.initials = system, initials
        self.model = mujoco.MjModel.from_xml_path(str(system.mjcf_path))
        self.data = mujoco.MjData(self.model)
        self._qpos = list(system.qpos_index)
        self._npos = len(self._qpos)
        self._angles = np.array(system.angle_state)

    def reset(self, state: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qpos] = state[: self._npos]
        self.data.qvel[:] = state[self._npos:]

    def state(self) -> np.ndarray:
        return np.concatenate([self.data.qpos[self._qpos], self.data.qvel])

    def sensor(self) -> np.ndarray:
        """What the sensors report: the state with angles wrapped to [-pi, pi)."""
        s = self.state()
        return np.where(self._angles, wrap_angle(s), s)

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        sensor = self.sensor()
        return sensor, quantize_state(sensor)

    def step(self, force: float) -> None:
        self.data.ctrl[:] = force
        for _ in range(self.system.control_substeps):
            mujoco.mj_step(self.model, self.data)

    # -- the stage ------------------------------------------------------------------------
    def begin(self, episode: int, tier) -> tuple[np.ndarray, np.ndarray]:
        self.reset(self.initials[episode])
        return self.measure()

    def apply(self, tier, command) -> tuple[np.ndarray | None, np.ndarray | None, bool, bool]:
        """(sensor, measured, terminated, truncated) after one control period of ``command``."""
        self.step(float(command))
        s = self.state()
        if self.system.terminated(s[None])[0] or not np.isfinite(s).all():
            return None, None, True, False
        return (*self.measure(), False, False)

    def success(self, terminated: bool) -> dict[str, bool]:
        if terminated:
            return {k: False for k in self.system.success_metrics}
        return {k: bool(v[0]) for k, v in self.system.success(self.state()[None]).items()}


@dataclass
class Episode:
    initial: np.ndarray
    states: np.ndarray
    """true states, (steps + 1, n_state), float64"""
    inputs: np.ndarray
    """the quantised measured state each step, (steps, n_state) float32"""
    commands: np.ndarray
    """per step: the force (float32, (steps,)), or the joint targets ((steps, n_action))"""
    faults: np.ndarray
    latency_ns: np.ndarray
    terminated: bool
    success: dict[str, bool]
    wall_s: float = 0.0
    d_target: float = float("nan")
    """max |command - the shadow tier's on the same measured state| (NaN: no shadow)"""

    @property
    def steps(self) -> int:
        return len(self.commands)

    @property
    def targets(self) -> np.ndarray:
        """The commands of a tier with several outputs (an actuated plant's joint targets)."""
        return self.commands

    @property
    def z(self) -> np.ndarray:
        """The first state entry after each step (the quadruped's base height z)."""
        return self.states[1:, 0]

    def prev_actions(self, action_scale: float) -> np.ndarray:
        """The previous action (in [-1, 1]) each step's observation holds: exact, since the
        command is the clipped action times a power of two."""
        a = self.commands / np.float32(action_scale)
        return np.concatenate([[np.float32(0.0)], a[:-1]]).astype(np.float32)


@dataclass
class TierRun:
    name: str
    episodes: list[Episode] = field(default_factory=list)
    wall_s: float = 0.0
    """time in the lockstep loop (physics, encoding, the tier)"""
    extra: dict = field(default_factory=dict)
    sim_s: float = 0.0
    """simulated time flown"""
    bus_load: dict[str, float] = field(default_factory=dict)
    """per bus, the share of its bitrate the frames took (a stage with actuator buses)"""
    tier: object = None
    """the tier flown (its counters: firmware and PIL statistics)"""

    @property
    def steps(self) -> int:
        return sum(e.steps for e in self.episodes)


def episode_bytes(n_state: int, episode_steps: int) -> int:
    """What ``run_episode`` keeps for one episode (its arrays below)."""
    return (episode_steps + 1) * n_state * 8 + episode_steps * (n_state * 4 + 4 + 8 + 8)


def run_episode(tier, stage, episode_steps: int, episode: int = 0, on_step=None,
                shadow=None) -> Episode:
    """One episode; ``on_step(tier, episode, step)`` runs before each step's action (the
    disturbed-run test stops processes there); ``shadow``, a second tier fed the same measured
    states (its largest command difference is the episode's ``d_target``). A SilError names
    tier, episode and step."""
    t_start = time.perf_counter()
    sensor, measured = _named(stage.begin, f"{tier.name} tier, episode {episode}, start",
                              episode, tier)
    initial = stage.state()
    _named(tier.reset, f"{tier.name} tier, episode {episode}, enable", sensor)
    if shadow is not None:
        shadow.reset(sensor)
    states, inputs, commands, faults, latency = [initial], [], [], [], []
    terminated = truncated = False
    d = 0.0
    for t in range(episode_steps):
        if on_step is not None:
            on_step(tier, episode, t)
        t0 = time.perf_counter_ns()
        answer = _named(tier.act, f"{tier.name} tier, episode {episode}, step {t}", sensor,
                        measured)
        latency.append(time.perf_counter_ns() - t0)
        if shadow is not None:
            d = max(d, float(np.abs(answer.command - shadow.act(sensor, measured).command).max()))
        inputs.append(measured)
        commands.append(answer.command)
        faults.append(answer.faults)
        sensor, measured, terminated, truncated = stage.apply(tier, answer.command)
        states.append(stage.state())
        if terminated or truncated:
            break
    if hasattr(tier, "end_episode"):
        _named(tier.end_episode, f"{tier.name} tier, episode {episode}, disable")
    return Episode(initial, np.array(states), np.array(inputs, dtype=np.float32),
                   np.array(commands), np.array(faults, dtype=np.int64),
                   np.array(latency, dtype=np.int64), terminated, stage.success(terminated),
                   time.perf_counter() - t_start, d if shadow is not None else float("nan"))


def _named(call, where: str, *args):
    """call(*args); a SilError is raised again with ``where`` in front of its message."""
    try:
        return call(*args)
    except SilError as exc:
        raise type(exc)(f"{where}: {exc}") from None


def run_tier(tier, stage, episodes: int, episode_steps: int, on_step=None,
             shadow=None) -> TierRun:
    """``episodes`` episodes of ``tier`` on ``stage`` (the same seeds give every tier the same
    starts)."""
    run = TierRun(tier.name, tier=tier)
    t0 = time.perf_counter()
    for i in range(episodes):
        run.episodes.append(run_episode(tier, stage, episode_steps, i, on_step, shadow))
    run.wall_s = time.perf_counter() - t0
    run.sim_s = run.steps * stage.system.control_dt()
    return run


# -- metrics ------------------------------------------------------------------------------------
def success_rates(run: TierRun) -> dict[str, float]:
    n = max(len(run.episodes), 1)
    names = run.episodes[0].success.keys() if run.episodes else []
    return {k: sum(e.success[k] for e in run.episodes) / n for k in names}


def latency_us(run: TierRun) -> dict[str, float]:
    lat = np.concatenate([e.latency_ns for e in run.episodes]) / 1e3
    return {f"p{p}": float(np.percentile(lat, p)) for p in (50, 90, 99)} | {"max": float(lat.max())}


def loop_rate(run: TierRun, control_dt: float) -> dict[str, float]:
    rate = run.steps / run.wall_s if run.wall_s > 0 else float("inf")
    return {"steps_per_s": rate, "x_real_time": rate * control_dt}


def torch_actions(run: TierRun, policy) -> list[np.ndarray]:
    """Per episode, torch's action (in [-1, 1]) on the observations the tier's loop produced
    (its quantised state and its own previous action), one batch per episode."""
    scale = float(policy.system.action_scale[0])
    out = []
    for e in run.episodes:
        action, _, _ = policy.rollout_step(e.inputs, e.prev_actions(scale)[:, None])
        out.append(np.asarray(action[:, 0], dtype=np.float32))
    return out


def c_commands(run: TierRun, cpolicy) -> list[np.ndarray]:
    """Per episode, the in-process C's command fed the same decoded values as the tier (a fresh
    context per episode, stepped in order)."""
    out = []
    for e in run.episodes:
        cpolicy.reset()
        ref = np.empty(e.steps, dtype=np.float32)
        for i, q in enumerate(e.inputs):
            _, cmd = cpolicy.step(q)
            ref[i] = np.asarray(cmd, dtype=np.float32).reshape(-1)[0]
        out.append(ref)
    return out


def bit_mismatch_steps(commands: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Steps where two float32 command arrays differ in any bit."""
    return np.flatnonzero(commands.astype(np.float32).view(np.uint32)
                          != reference.astype(np.float32).view(np.uint32))


def divergence(run: TierRun, reference: TierRun, tol: float = 1e-3) -> dict[str, float]:
    """Trajectory divergence from the reference tier on the same initial states: the worst state
    difference over the common length, and the median first step where any entry differs by
    more than ``tol`` (the episode length when never)."""
    worst, first = 0.0, []
    for a, b in zip(run.episodes, reference.episodes):
        n = min(len(a.states), len(b.states))
        d = np.abs(a.states[:n] - b.states[:n]).max(axis=1)
        worst = max(worst, float(d.max()))
        over = np.flatnonzero(d > tol)
        first.append(int(over[0]) if len(over) else n - 1)
    return {"max_state_diff": worst, "median_first_step_over_tol": float(np.median(first)),
            "identical_episodes": int(sum(
                len(a.states) == len(b.states) and np.array_equal(a.states, b.states)
                for a, b in zip(run.episodes, reference.episodes)))}
