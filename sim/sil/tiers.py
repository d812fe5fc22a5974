"""The controllers under test of a policy-action link, behind the loop's tier interface
(sim/sil/loop.py).

Each tier receives, every control step, the *sensor* state (true MuJoCo state with the angle
wrapped to [-pi, pi), float64) and its quantised float32 value, which is exactly what the
firmware decodes from the CAN frames (firmware/codec.py). The in-process tiers are fed the
quantised value, so all three see the same observation.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from firmware.codec import Command, Mode
from sim.sil.link import Link, LinkDown, SilError, SilTimeout
from sim.sil.loop import Answer


class TorchTier:
    """export.deployable.DeployablePolicy in eager torch, batch 1."""

    name = "torch"

    def __init__(self, policy):
        self.policy = policy
        self.prev = np.zeros((1, policy.system.n_action), dtype=np.float32)

    def reset(self, sensor: np.ndarray | None = None) -> None:
        self.prev[:] = 0.0

    def act(self, sensor: np.ndarray, state_q: np.ndarray) -> Answer:
        action, command, status = self.policy.rollout_step(state_q[None], self.prev)
        self.prev = action
        return Answer(np.float32(command[0, 0]), int(status[0]))

    def close(self) -> None:
        pass


class CTier:
    """The generated C, in process through ctypes (export.measure.cpolicy.CPolicy; a
    controlled step's CStep in sim.sil.actuated.CJointTier), fed the measured value;
    ``errors`` counts the steps it answered with an error code."""

    name = "c"

    def __init__(self, c):
        self.c = c
        self.errors = 0

    def reset(self, sensor: np.ndarray | None = None) -> None:
        self.c.reset()

    def act(self, sensor: np.ndarray, measured: np.ndarray) -> Answer:
        rc, out = self.c.step(measured)
        self.errors += rc != 0
        return Answer(self.output(out), int(rc))

    @staticmethod
    def output(out) -> np.ndarray | np.float32:
        """The cartpole's force: the one output, float32."""
        return np.float32(np.asarray(out, dtype=np.float32).reshape(-1)[0])

    def close(self) -> None:
        pass


class FirmwareTier:
    """The firmware over CAN: state frames and a step frame out (one write), the action and the
    status with that SEQ back.

    In lockstep SIM_STEP carries the episode's simulated time (the firmware's clock) and the
    harness waits for each answer as long as ``link.answer_timeout_s`` (long: a stopped process
    only delays the run); in real time SIM_TIME is informational and the wait is short."""

    name = "firmware"

    def __init__(self, link: Link, *, process=None, lockstep: bool = True,
                 control_dt: float = 1 / 60):
        self.link, self.process, self.lockstep = link, process, lockstep
        self.dt_us = control_dt * 1e6
        self.seq = 0
        self.step_index = 0
        """steps since the last enable: SIM_TIME = step_index * control period"""

    def _guard(self, call, *args, **kwargs):
        """Run a link call; a firmware process that died is named instead of the link error."""
        try:
            return call(*args, **kwargs)
        except SilError as exc:
            # a link that broke may be a firmware that is dying: give the kernel a moment
            wait_s = 2.0 if isinstance(exc, LinkDown) else 0.0
            note = self.process.exit_note(wait_s) if self.process is not None else ""
            if note:
                raise LinkDown(f"{note}: {exc}") from None
            raise

    def _mode_command(self, command: Command, want: set[int]) -> dict:
        self._guard(self.link.send, self.link.codec.command_frame(command))
        deadline = time.monotonic() + self.link.answer_timeout_s
        while True:
            status = self._guard(self.link.wait_for, "FW_STATUS",
                                 timeout_s=max(deadline - time.monotonic(), 1e-3),
                                 what=f" after {command.name}")
            if status.signals["MODE"] in want:
                return status.signals

    def reset(self, sensor: np.ndarray | None = None) -> None:
        status = self._mode_command(Command.ENABLE, {Mode.RUNNING, Mode.FAULT})
        if status["MODE"] != Mode.RUNNING:
            raise SilError(f"firmware refuses to run: mode FAULT, faults 0x{status['FAULTS']:02X} "
                           "(0x20: the policy self-test failed)")
        self.step_index = 0

    def end_episode(self) -> None:
        """Disable between episodes (in real time the watchdog would count the pause)."""
        self._mode_command(Command.DISABLE, {Mode.DISABLED, Mode.FAULT})

    def sim_time_us(self) -> int:
        return int(round(self.step_index * self.dt_us))

    def step_frames(self, sensor: np.ndarray | None) -> list:
        """The frames of the next step (no state frames when ``sensor`` is None); advances SEQ
        and the simulated clock whether or not they are sent."""
        self.seq = (self.seq + 1) & 0xFFFF
        codec = self.link.codec
        msgs = [] if sensor is None else codec.state_frames(self.seq, sensor)
        msgs.append(codec.step_frame(self.seq, self.sim_time_us(), self.lockstep))
        self.step_index += 1
        return msgs

    def answer(self, seq: int, timeout_s: float | None = None) -> tuple[dict, dict]:
        """(FW_ACTION, FW_STATUS) signals for ``seq``."""
        sent_at = int(round((self.step_index - 1) * self.dt_us))
        what = (f" (lockstep, the step at SIM_TIME {sent_at} us: is the firmware process stopped "
                "or stuck?)" if self.lockstep else " (real time: is the firmware running?)")
        action = self._guard(self.link.wait_for, "FW_ACTION", seq, timeout_s, what)
        status = self._guard(self.link.wait_for, "FW_STATUS", seq, timeout_s, what)
        return action.signals, status.signals

    def act(self, sensor: np.ndarray, state_q: np.ndarray) -> Answer:
        msgs = self.step_frames(sensor)
        self._guard(self.link.send_many, msgs)
        action, _ = self.answer(self.seq)
        return Answer(self.link.codec.action_value(action), int(action["FAULTS"]))

    def close(self) -> None:
        self.link.close()
        if self.process is not None:
            self.process.close()


def load_torch_policy(run_dir: Path):
    """The deployable torch policy of a run (actor.pt)."""
    from export.deployable import DeployablePolicy
    from plants.systems import get_system
    from common.actor_file import load_actor

    mlp, meta = load_actor(Path(run_dir) / "actor.pt")
    return DeployablePolicy(get_system(meta["system"], meta["scale_reading"]),
                            meta["augmentation_group"], mlp)


def load_c_policy(policy_dir: Path):
    """The generated C of a run, compiled and loaded in process."""
    from export.measure.cpolicy import CPolicy

    return CPolicy.build(Path(policy_dir))


__all__ = ["Answer", "TorchTier", "CTier", "FirmwareTier", "SilTimeout", "load_torch_policy",
           "load_c_policy"]
