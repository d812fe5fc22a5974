"""Fault injection through the harness: what the link can do wrong, and what the firmware must do.

Each scenario enables the firmware, runs a good step, injects one fault on the CAN link, and
checks the firmware's observable answer (FW_ACTION force and fault bits, FW_STATUS counters).
The watchdog scenarios depend on the mode: in real time wall-clock silence trips it; in
lockstep wall-clock pauses change nothing and simulated time without valid state (missing state
frames, missing SIM_STEPs) trips it at the same step every run. ``run_scenarios`` returns one
row per scenario of the tier's mode; tests/sil asserts every row, and ``python -m sim.sil ...
--faults`` prints them.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import can
import numpy as np

from firmware.codec import FRAME_SIGNALS, Command, Fault, Mode
from sim.sil.link import SilTimeout
from sim.sil.tiers import FirmwareTier

STATE = np.array([0.2, 0.1, -0.3, 0.4])
"""a plausible sensor state near upright"""
QUIET_FRACTION = 0.3
"""how long "no answer" is waited for, as a fraction of the firmware's timeout"""


@dataclass
class Outcome:
    name: str
    expected: str
    observed: str
    ok: bool


class Injector:
    """Sends one step's frames through a tier's link with a fault applied."""

    def __init__(self, tier: FirmwareTier, timeout_s: float):
        self.tier, self.link, self.codec = tier, tier.link, tier.link.codec
        self.timeout_s = timeout_s
        self.quiet_s = timeout_s * QUIET_FRACTION
        self.dt_us = tier.dt_us

    def steps_within_timeout(self) -> int:
        """How many steps may be lost before the next one is still inside the timeout (in
        lockstep each lost step is one control period of simulated time; in real time 3)."""
        if not self.tier.lockstep:
            return 3
        return int(self.timeout_s * 1e6 / self.dt_us + 1e-6) - 1

    def frames(self, state=STATE) -> list[can.Message]:
        """The next step's frames (state frames only when ``state`` is not None): SEQ and, in
        lockstep, simulated time advance by one step whether or not they are sent."""
        return self.tier.step_frames(state)

    def send(self, frames: list[can.Message]) -> None:
        self.link.send_many(frames)

    def answer(self, seq: int | None = None, timeout_s: float | None = None):
        """(action signals, status signals) for seq, or (None, None) when none came within
        ``timeout_s`` (default: the link's answer deadline, long in lockstep)."""
        seq = self.tier.seq if seq is None else seq
        try:
            return self.tier.answer(seq, timeout_s)
        except SilTimeout:
            return None, None

    def good_step(self):
        self.send(self.frames())
        return self.answer()

    def restart(self) -> dict:
        self.link.drain(0.01)
        self.tier.reset()
        action, status = self.good_step()
        assert action is not None and action["FAULTS"] == 0, f"firmware not healthy: {action}"
        return status



def _u(action: dict) -> float:
    """The action entry of a decoded one-action FW_ACTION (FORCE for the cartpole)."""
    return next(v for k, v in action.items() if k not in FRAME_SIGNALS)

def fault_names(bits: int) -> str:
    return "|".join(f.name for f in Fault if bits & f) or "none"


def _fmt(action, status) -> str:
    if action is None:
        return "no answer"
    mode = "" if status is None else f", mode {Mode(status['MODE']).name}"
    return f"{_u(action):+.4g} N, faults {fault_names(action['FAULTS'])}{mode}"


def _flip(msg: can.Message, byte: int) -> can.Message:
    data = bytearray(msg.data)
    data[byte] ^= 0x21
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=False)


def scenarios(inj: Injector) -> list[tuple[str, str, Callable[[], tuple[str, bool]]]]:
    """(name, expected behaviour, run) triples; run returns (observed, ok)."""
    codec = inj.codec

    def drop_one():
        pos, _vel, step = inj.frames()
        inj.send([pos, step])
        a, s = inj.answer()
        after = inj.good_step()[0]
        return _fmt(a, s), (a is not None and _u(a) == 0 and a["FAULTS"] == Fault.MISSING
                            and after["FAULTS"] == 0)

    def drop_step_frame():
        frames = inj.frames()
        inj.send(frames[:2])
        a, _ = inj.answer(timeout_s=inj.quiet_s)
        b, s = inj.good_step()
        return f"dropped step: {_fmt(a, None)}; next: {_fmt(b, s)}", a is None and b["FAULTS"] == 0

    def drop_k():
        k = inj.steps_within_timeout()
        for _ in range(k):
            inj.frames()  # the steps are lost entirely, within the timeout
        b, s = inj.good_step()
        return f"{k} steps lost: {_fmt(b, s)}", b["FAULTS"] == 0 and s["MODE"] == Mode.RUNNING

    def sim_gap(with_state_missing: bool):
        """Lockstep: simulated time runs on without a valid state; the watchdog must trip at
        the first SIM_STEP more than the timeout after the last valid one, in two runs alike."""
        trips = []
        for _ in range(2):
            inj.restart()
            valid_at = inj.tier.step_index - 1
            for n in range(1, 20):
                frames = inj.frames(None)
                if not with_state_missing and n % 2:
                    continue  # this SIM_STEP is lost: only every second one arrives
                inj.send(frames)
                a, s = inj.answer()
                if a is not None and a["FAULTS"] & Fault.TIMEOUT:
                    trips.append((n, a, s))
                    break
        t = lambda k: int(round(k * inj.dt_us))  # noqa: E731 - SIM_TIME of step k, as sent
        want = next(n for n in range(1, 20) if (with_state_missing or n % 2 == 0)
                    and t(valid_at + n) - t(valid_at) > round(inj.timeout_s * 1e6))
        n, a, s = trips[-1] if trips else (None, None, None)
        ok = ([t[0] for t in trips] == [want, want] and _u(a) == 0
              and s["MODE"] == Mode.FAULT)
        return (f"tripped {[t[0] for t in trips]} steps ({inj.dt_us / 1e3:.2f} ms each) after the "
                f"last valid state at step {valid_at}; expected {want} both times: {_fmt(a, s)}",
                ok)

    def wall_stall():
        frames = inj.frames()
        time.sleep(inj.timeout_s * 4)  # a stopped simulator: no simulated time passes
        inj.send(frames)
        a, s = inj.answer()
        return _fmt(a, s), a is not None and a["FAULTS"] == 0

    def clock_mismatch():
        inj.tier.lockstep = not inj.tier.lockstep
        try:
            frames = inj.frames()
        finally:
            inj.tier.lockstep = not inj.tier.lockstep
        inj.send(frames)
        a, s = inj.answer()
        b, _ = inj.good_step()
        return (f"{_fmt(a, s)}; next: {_fmt(b, None)}",
                _u(a) == 0 and a["FAULTS"] == Fault.CLOCK and b["FAULTS"] == 0)

    def drop_all():
        time.sleep(inj.timeout_s * 2)
        watchdog = inj.link.wait_for("FW_ACTION").signals
        b, s = inj.good_step()
        latched = _u(b) == 0 and b["FAULTS"] & Fault.TIMEOUT and s["MODE"] == Mode.FAULT
        inj.link.send(codec.command_frame(Command.DISABLE))
        still = inj.link.wait_for("FW_STATUS").signals["MODE"] == Mode.FAULT
        inj.tier.reset()
        c, _ = inj.good_step()
        return (f"watchdog: {_u(watchdog):+.4g} N {fault_names(watchdog['FAULTS'])}; next: "
                f"{_fmt(b, s)}; after enable: {_fmt(c, None)}",
                bool(watchdog["FAULTS"] & Fault.TIMEOUT and _u(watchdog) == 0 and latched
                     and still and c["FAULTS"] == 0))

    def delay_short():
        frames = inj.frames()
        time.sleep(inj.timeout_s / 4)
        inj.send(frames)
        a, s = inj.answer()
        return _fmt(a, s), a is not None and a["FAULTS"] == 0

    def delay_long():
        frames = inj.frames()
        time.sleep(inj.timeout_s * 1.5)
        inj.send(frames)
        a, s = inj.answer()
        inj.tier.reset()
        return _fmt(a, s), a is not None and _u(a) == 0 and bool(a["FAULTS"] & Fault.TIMEOUT)

    def duplicate():
        before = inj.link.last_status["REJECTED_SEQ"]
        frames = inj.frames()
        inj.send(frames + frames)
        a, s = inj.answer()
        extra, _ = inj.answer(timeout_s=inj.quiet_s)
        nxt, s2 = inj.good_step()
        return (f"{_fmt(a, s)}; second copy: {_fmt(extra, None)}; REJECTED_SEQ +"
                f"{s2['REJECTED_SEQ'] - before}",
                a["FAULTS"] == 0 and extra is None and s2["REJECTED_SEQ"] - before == 1)

    def reorder():
        pos, vel, step = inj.frames()
        inj.send([step, vel, pos])  # the step overtakes its state
        a, s = inj.answer()
        old_seq = inj.tier.seq
        pos2, vel2, step2 = inj.frames()
        inj.send([vel2, pos2, step2])  # state frames swapped: fine
        b, s2 = inj.answer()
        inj.send([step])  # the old step again: stale
        stale, _ = inj.answer(old_seq, timeout_s=inj.quiet_s)
        c, s3 = inj.good_step()
        return (f"step first: {_fmt(a, s)}; vel before pos: {_fmt(b, s2)}; stale resend: "
                f"{_fmt(stale, None)}",
                a["FAULTS"] == Fault.MISSING and b["FAULTS"] == 0 and stale is None
                and s3["REJECTED_SEQ"] - s2["REJECTED_SEQ"] == 1)

    def corrupt():
        before = inj.link.last_status["BAD_FRAME"]
        pos, vel, step = inj.frames()
        inj.send([_flip(pos, 2), vel, step])
        a, s = inj.answer()
        return (f"{_fmt(a, s)}, BAD_FRAME +{s['BAD_FRAME'] - before}",
                _u(a) == 0 and a["FAULTS"] == Fault.MISSING | Fault.BAD_FRAME
                and s["BAD_FRAME"] - before == 1)

    def nan_state():
        bad = STATE.copy()
        bad[1] = np.nan
        inj.send(inj.frames(bad))
        a, s = inj.answer()
        return _fmt(a, s), _u(a) == 0 and a["FAULTS"] == Fault.NONFINITE

    def out_of_range():
        bad = STATE.copy()
        bad[2] = 25.0
        inj.send(inj.frames(bad))
        a, s = inj.answer()
        return _fmt(a, s), _u(a) == 0 and a["FAULTS"] == Fault.RANGE

    def unknown_ids():
        before = inj.link.last_status["UNKNOWN_ID"]
        pos, vel, step = inj.frames()
        noise = [can.Message(arbitration_id=0x7FF, data=b"\xff" * 8, is_extended_id=False),
                 can.Message(arbitration_id=0x123, data=b"", is_extended_id=False)]
        inj.send([pos, noise[0], vel, noise[1], step])
        a, s = inj.answer()
        return (f"{_fmt(a, s)}, UNKNOWN_ID +{s['UNKNOWN_ID'] - before}",
                a["FAULTS"] == 0 and s["UNKNOWN_ID"] - before == 2)

    if inj.tier.lockstep:
        watchdog = [
            ("missing state, simulated gap", "0 N + TIMEOUT at the first step past the timeout in "
             "simulated time, the same step in two runs", lambda: sim_gap(True)),
            ("missing SIM_STEPs, simulated gap", "as above with every second SIM_STEP lost",
             lambda: sim_gap(False)),
            ("wall-clock stall", "4x the timeout of host time between two steps: normal answer",
             wall_stall),
            ("real-time step", "a step without the LOCKSTEP flag: 0 N + CLOCK, then normal",
             clock_mismatch)]
    else:
        watchdog = [
            ("drop all", "after the timeout: 0 N + TIMEOUT, FAULT latched through disable, "
                         "cleared by enable", drop_all),
            ("delay < timeout", "normal answer", delay_short),
            ("delay > timeout", "0 N + TIMEOUT (latched)", delay_long),
            ("lockstep step", "a step with the LOCKSTEP flag: 0 N + CLOCK, then normal",
             clock_mismatch)]
    return [
        ("drop one frame", "safe action (0 N) + MISSING for that step, then normal", drop_one),
        ("drop the step frame", "no answer for that SEQ, next step normal", drop_step_frame),
        ("drop steps within the timeout", "next step normal, no fault", drop_k),
        *watchdog,
        ("duplicate", "one answer, the copy counted in REJECTED_SEQ", duplicate),
        ("reorder", "step before its state: 0 N + MISSING; swapped state frames fine; stale "
                    "step ignored and counted", reorder),
        ("corrupt byte", "frame rejected by CRC: 0 N + MISSING + BAD_FRAME", corrupt),
        ("NaN state", "0 N + NONFINITE", nan_state),
        ("out-of-range state", "0 N + RANGE", out_of_range),
        ("unknown ids", "ignored, counted in UNKNOWN_ID, step normal", unknown_ids),
    ]


def run_scenarios(tier: FirmwareTier, timeout_s: float) -> list[Outcome]:
    inj = Injector(tier, timeout_s)
    out = []
    for name, expected, run in scenarios(inj):
        inj.restart()
        try:
            observed, ok = run()
        except (SilTimeout, AssertionError, TypeError, KeyError) as exc:
            observed, ok = f"{type(exc).__name__}: {exc}", False
        out.append(Outcome(name, expected, observed, bool(ok)))
    return out
