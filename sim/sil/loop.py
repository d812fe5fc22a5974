"""MuJoCo in lockstep with one controller under test, and the per-tier metrics.

One episode: reset the plant to a seeded initial state; each control step read the sensor state
(angle wrapped, quantised as on the CAN link), ask the tier for a force (the firmware tier
sends the frames and blocks for the answer with the same SEQ, failing after a wall-clock
limit: long in lockstep, where only the simulator's clock counts), then step physics ``control_substeps`` times. The episode ends on termination
(|x| > 3 m or a non-finite state: a failure) or after ``episode_steps`` (success judged on the
final state, SPEC.md). Observation noise is off in SIL: the harness checks that the three
implementations compute the same thing on the same inputs; noise would only be one more
identical input.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from firmware.codec import quantize_state
from plants.system import System, wrap_angle
from sim.sil.link import SilError


def initial_states(system: System, n: int, seed: int) -> np.ndarray:
    """SPEC's random initial states, the same for every tier given the seed."""
    return np.random.default_rng(seed).uniform(system.init_low, system.init_high,
                                               (n, system.n_state))


class Plant:
    """One MuJoCo simulation of a system, stepped by force commands."""

    def __init__(self, system: System):
        self.system = system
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

    def step(self, force: float) -> None:
        self.data.ctrl[:] = force
        for _ in range(self.system.control_substeps):
            mujoco.mj_step(self.model, self.data)


@dataclass
class Episode:
    initial: np.ndarray
    states: np.ndarray
    """true states, (steps + 1, n_state), float64"""
    inputs: np.ndarray
    """the quantised sensor state each step, (steps, n_state) float32"""
    commands: np.ndarray
    """force per step, float32"""
    faults: np.ndarray
    latency_ns: np.ndarray
    terminated: bool
    success: dict[str, bool]

    @property
    def steps(self) -> int:
        return len(self.commands)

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
    """time in the lockstep loop (physics, encoding, the tier), shadow checks excluded"""
    extra: dict = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return sum(e.steps for e in self.episodes)


def episode_bytes(n_state: int, episode_steps: int) -> int:
    """What ``run_episode`` allocates for one episode (its arrays below)."""
    return (episode_steps + 1) * n_state * 8 + episode_steps * (n_state * 4 + 4 + 8 + 8)


def run_episode(tier, plant: Plant, initial: np.ndarray, episode_steps: int, episode: int = 0,
                on_step=None) -> Episode:
    """One episode; ``on_step(tier, episode, step)`` runs before each step's action (the
    disturbed-run test stops processes there). A SilError names tier, episode and step."""
    system = plant.system
    plant.reset(initial)
    _named(tier.reset, f"{tier.name} tier, episode {episode}, enable")
    n = system.n_state
    states = np.empty((episode_steps + 1, n))
    inputs = np.empty((episode_steps, n), dtype=np.float32)
    commands = np.empty(episode_steps, dtype=np.float32)
    faults = np.empty(episode_steps, dtype=np.int64)
    latency = np.empty(episode_steps, dtype=np.int64)
    states[0] = plant.state()
    terminated, t = False, 0
    for t in range(episode_steps):
        sensor = plant.sensor()
        q = quantize_state(sensor)
        if on_step is not None:
            on_step(tier, episode, t)
        t0 = time.perf_counter_ns()
        answer = _named(tier.act, f"{tier.name} tier, episode {episode}, step {t}", sensor, q)
        latency[t] = time.perf_counter_ns() - t0
        inputs[t], commands[t], faults[t] = q, answer.command, answer.faults
        plant.step(float(answer.command))
        states[t + 1] = plant.state()
        s = states[t + 1][None]
        if system.terminated(s)[0] or not np.isfinite(s).all():
            terminated = True
            break
    steps = t + 1
    if hasattr(tier, "end_episode"):
        _named(tier.end_episode, f"{tier.name} tier, episode {episode}, disable")
    success = ({k: False for k in system.success_metrics} if terminated else
               {k: bool(v[0]) for k, v in system.success(states[steps][None]).items()})
    return Episode(initial, states[: steps + 1], inputs[:steps], commands[:steps],
                   faults[:steps], latency[:steps], terminated, success)


def _named(call, where: str, *args):
    """call(*args); a SilError is raised again with ``where`` in front of its message."""
    try:
        return call(*args)
    except SilError as exc:
        raise type(exc)(f"{where}: {exc}") from None


def run_tier(tier, system: System, initials: np.ndarray, episode_steps: int,
             on_step=None) -> TierRun:
    plant = Plant(system)
    run = TierRun(tier.name)
    t0 = time.perf_counter()
    for i, initial in enumerate(initials):
        run.episodes.append(run_episode(tier, plant, initial, episode_steps, i, on_step))
    run.wall_s = time.perf_counter() - t0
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
