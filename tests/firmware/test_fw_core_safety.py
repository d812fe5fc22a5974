"""The firmware core's safety behaviour (fw_core.h), driven frame by frame with a fake HAL and
an explicit clock, on the stand-in policy of firmware/fuzz/stub_policy:
command = clip(x + 2 theta + 0.1 x_dot + 0.2 theta_dot + 2 prev_action, +-4)."""
from __future__ import annotations

import numpy as np
import pytest

from common.targets import SELF_TEST_TOL
from firmware.codec import STATE_RAW_NA, Command, Fault, Mode

GOOD = np.array([0.25, 0.125, 0.5, -0.25])
# stub on GOOD from rest: 0.25 + 0.25 + 0.05 - 0.05 = 0.5 N (in float32 arithmetic)
GOOD_FORCE = np.float32(0.5)


def actions(frames):
    return [f for f in frames if f.name == "FW_ACTION"]


def action_for(frames, seq):
    """The one FW_ACTION answering ``seq`` (a watchdog expiry sends its own, with the old SEQ)."""
    acts = [f.signals for f in actions(frames) if f.signals["SEQ"] == seq]
    assert len(acts) == 1, frames
    return acts[0]


def only_action(frames):
    acts = actions(frames)
    assert len(acts) == 1, frames
    return acts[0].signals


def test_starts_disabled_and_enable_runs(core):
    """After init the core is DISABLED and answers steps with 0 N; enable -> RUNNING, status sent."""
    assert core.mode == Mode.DISABLED
    assert only_action(core.step(1, GOOD, 1000))["FORCE"] == 0.0
    status = core.enable(2000)
    assert [f.name for f in status] == ["FW_STATUS"]
    assert status[0].signals["MODE"] == Mode.RUNNING


def test_step_runs_policy_and_echoes_seq(core):
    """A complete step is answered by FW_ACTION then FW_STATUS with the same SEQ and the policy's force."""
    core.enable(0)
    frames = core.step(7, GOOD, 1000)
    assert [f.name for f in frames] == ["FW_ACTION", "FW_STATUS"]
    assert frames[0].signals == {**frames[0].signals, "SEQ": 7, "FORCE": GOOD_FORCE, "FAULTS": 0}
    assert frames[1].signals["SEQ"] == 7 and frames[1].signals["MODE"] == Mode.RUNNING
    # the context carries the previous action: 0.5 + 2 * (0.5 / 4) = 0.75
    assert only_action(core.step(8, GOOD, 2000))["FORCE"] == np.float32(0.75)


def test_timeout_latches_fault_until_enable(core):
    """No valid state for longer than the timeout: safe action, FAULT with TIMEOUT, latched through
    later good steps and a disable; only enable clears it."""
    core.enable(0)
    core.step(1, GOOD, 10_000)
    core.tick(60_000)  # 50 ms since the last valid state: not yet
    assert core.mode == Mode.RUNNING and core.sent() == []
    core.tick(60_001)
    frames = core.sent()
    assert only_action(frames)["FORCE"] == 0.0 and only_action(frames)["FAULTS"] & Fault.TIMEOUT
    assert core.mode == Mode.FAULT and core.counters.timeouts == 1
    act = only_action(core.step(2, GOOD, 61_000))
    assert act["FORCE"] == 0.0 and act["FAULTS"] & Fault.TIMEOUT
    core.send(core.codec.command_frame(Command.DISABLE), 62_000)
    assert core.sent()[0].signals["MODE"] == Mode.FAULT
    core.enable(63_000)
    assert core.mode == Mode.RUNNING
    act = only_action(core.step(1, GOOD, 64_000))
    assert act["FORCE"] == GOOD_FORCE and act["FAULTS"] == 0


def test_late_step_cannot_hide_expired_watchdog(core):
    """A step arriving after the timeout, with no tick in between, is answered with the safe action
    and the fault is latched (the watchdog runs before every frame)."""
    core.enable(0)
    act = action_for(core.step(1, GOOD, 50_001), 1)
    assert act["FORCE"] == 0.0 and act["FAULTS"] & Fault.TIMEOUT
    assert core.mode == Mode.FAULT


def test_enable_after_fault_restarts_cleanly(core):
    """Enable after a fault re-initialises the policy context and accepts any SEQ again."""
    core.enable(0)
    core.step(100, GOOD, 1000)
    core.tick(100_000)
    core.sent()
    core.enable(100_001)
    act = only_action(core.step(1, GOOD, 101_000))  # seq 1 < 100: accepted after enable
    assert act["FORCE"] == GOOD_FORCE and act["FAULTS"] == 0


@pytest.mark.parametrize("index", range(4))
def test_not_available_value_gives_safe_action(core, index):
    """A state value sent as "not available" (NaN in the simulator): safe action and NONFINITE for
    that step only; the previous action is reset to 0 and the next good step runs the policy."""
    core.enable(0)
    core.step(1, GOOD, 1000)
    bad = GOOD.copy()
    bad[index] = np.nan
    act = only_action(core.step(2, bad, 2000))
    assert act["FORCE"] == 0.0 and act["FAULTS"] == Fault.NONFINITE
    assert core.prev_action == 0.0 and core.counters.invalid_state == 1
    assert only_action(core.step(3, GOOD, 3000))["FORCE"] == GOOD_FORCE
    assert core.mode == Mode.RUNNING


@pytest.mark.parametrize("index,value", [(0, 4.1), (1, -4.5), (2, 20.5), (3, -101.0)])
def test_out_of_range_value_gives_safe_action(core, index, value):
    """A state value outside its DBC range: safe action and RANGE for that step."""
    core.enable(0)
    bad = GOOD.copy()
    bad[index] = value
    act = only_action(core.step(1, bad, 1000))
    assert act["FORCE"] == 0.0 and act["FAULTS"] == Fault.RANGE


def test_invalid_states_feed_no_watchdog(core):
    """Only valid states feed the watchdog: invalid ones for longer than the timeout latch a fault."""
    core.enable(0)
    bad = GOOD.copy()
    bad[0] = np.nan
    for seq, t in enumerate(range(10_000, 60_000, 10_000), start=1):
        core.step(seq, bad, t)
    assert core.mode == Mode.RUNNING
    act = action_for(core.step(9, GOOD, 50_001), 9)
    assert act["FAULTS"] & Fault.TIMEOUT and core.mode == Mode.FAULT


def test_missing_or_mismatched_state_gives_safe_action(core):
    """A step without both state frames of its SEQ (one dropped, or from another step) is answered
    with the safe action and MISSING, counted in MISSING_STATE."""
    core.enable(0)
    pos, vel = core.codec.state_frames(1, GOOD)
    core.send(pos, 1000)
    core.send(core.codec.step_frame(1, 0), 1000)
    act = only_action(core.sent())
    assert act["FORCE"] == 0.0 and act["FAULTS"] == Fault.MISSING
    old_pos, _ = core.codec.state_frames(1, GOOD)
    _, new_vel = core.codec.state_frames(2, GOOD)
    core.send(old_pos, 2000)
    core.send(new_vel, 2000)
    core.send(core.codec.step_frame(2, 0), 2000)
    frames = core.sent()
    assert only_action(frames)["FAULTS"] == Fault.MISSING
    assert frames[-1].signals["MISSING_STATE"] == 2


def test_state_is_consumed_by_its_step(core):
    """State frames serve one step only: a step repeating without new state is MISSING."""
    core.enable(0)
    core.step(1, GOOD, 1000)
    core.send(core.codec.step_frame(2, 0), 2000)
    assert only_action(core.sent())["FAULTS"] == Fault.MISSING


def test_duplicate_and_stale_seq_are_counted_and_ignored(core):
    """A repeated SEQ or an older one gets no answer and is counted in REJECTED_SEQ; a gap is fine."""
    core.enable(0)
    core.step(10, GOOD, 1000)
    assert core.step(10, GOOD, 2000) == []
    assert core.step(9, GOOD, 3000) == []
    frames = core.step(12, GOOD, 4000)
    assert only_action(frames)["SEQ"] == 12
    assert frames[-1].signals["REJECTED_SEQ"] == 2
    assert core.counters.lost_seq == 1


def test_seq_wraps_around(core):
    """SEQ 65535 is followed by 0 (modulo 2^16), and 0 is then newer than 65535."""
    core.enable(0)
    core.step(65535, GOOD, 1000)
    assert only_action(core.step(0, GOOD, 2000))["SEQ"] == 0
    assert core.step(65535, GOOD, 3000) == []


def test_unknown_extended_and_remote_frames_are_counted_and_ignored(core):
    """Unknown ids, 29-bit ids and remote frames change nothing but UNKNOWN_ID."""
    import can

    core.enable(0)
    step = core.codec.step_frame(1, 0)
    for msg in (can.Message(arbitration_id=0x7FF, data=b"\1\2", is_extended_id=False),
                can.Message(arbitration_id=0x180, data=bytes(8), is_extended_id=False),
                can.Message(arbitration_id=step.arbitration_id, data=step.data, is_extended_id=True),
                can.Message(arbitration_id=step.arbitration_id, is_remote_frame=True, dlc=8,
                            is_extended_id=False)):
        core.send(msg, 500)
    assert core.sent() == []
    frames = core.step(1, GOOD, 1000)
    assert only_action(frames)["FORCE"] == GOOD_FORCE and only_action(frames)["FAULTS"] == 0
    assert frames[-1].signals["UNKNOWN_ID"] == 4


def test_corrupted_or_short_frames_are_rejected(core):
    """A frame with a flipped byte (CRC mismatch) or the wrong length is dropped and counted; the
    step that needed it gets the safe action with MISSING and BAD_FRAME."""
    import can

    core.enable(0)
    pos, vel = core.codec.state_frames(1, GOOD)
    corrupt = bytearray(pos.data)
    corrupt[1] ^= 0x10
    core.send(can.Message(arbitration_id=pos.arbitration_id, data=bytes(corrupt),
                          is_extended_id=False), 1000)
    core.send(can.Message(arbitration_id=vel.arbitration_id, data=bytes(vel.data)[:7],
                          is_extended_id=False), 1000)
    core.send(core.codec.step_frame(1, 0), 1000)
    frames = core.sent()
    act = only_action(frames)
    assert act["FORCE"] == 0.0 and act["FAULTS"] == Fault.MISSING | Fault.BAD_FRAME
    assert frames[-1].signals["BAD_FRAME"] == 2
    assert only_action(core.step(2, GOOD, 2000))["FAULTS"] == 0  # BAD_FRAME is per step


def test_crc_covers_the_id(core):
    """A valid payload under another known id fails its CRC (the id is part of the CRC)."""
    import can

    core.enable(0)
    pos, vel = core.codec.state_frames(1, GOOD)
    core.send(can.Message(arbitration_id=vel.arbitration_id, data=pos.data,
                          is_extended_id=False), 1000)
    assert core.counters.bad_frame == 1


def test_force_is_clamped_whatever_the_policy_returns(core):
    """A policy returning more than 4 N (no clipping, huge gain) is clamped to +-4 N with POLICY;
    a non-finite command becomes the safe action."""
    core.enable(0)
    core.clip.value, core.gain.value = 0, 1e6
    act = only_action(core.step(1, GOOD, 1000))
    assert act["FORCE"] == 4.0 and act["FAULTS"] == Fault.POLICY
    act = only_action(core.step(2, -GOOD, 2000))
    assert act["FORCE"] == -4.0
    core.gain.value = float("inf")
    act = only_action(core.step(3, np.zeros(4) + 2**-16, 3000))
    assert act["FORCE"] == 0.0 and act["FAULTS"] == Fault.POLICY


def test_action_never_leaves_limit(core):
    """Random states (valid, invalid, out of range) and random policy gains: |force| <= 4 N always,
    and exactly 0 N whenever a fault bit of the step is set (POLICY clamping aside)."""
    rng = np.random.default_rng(0)
    core.enable(0)
    t = 0
    for seq in range(1, 400):
        t += 1000
        core.clip.value = int(rng.integers(0, 2))
        core.gain.value = float(10.0 ** rng.uniform(-2, 8) * rng.choice([-1, 1]))
        state = rng.uniform(-150, 150, 4) * rng.choice([0.01, 1.0], 4)
        if rng.random() < 0.1:
            state[rng.integers(0, 4)] = np.nan
        act = only_action(core.step(seq, state, t))
        assert abs(act["FORCE"]) <= 4.0
        if act["FAULTS"] & ~int(Fault.POLICY):
            assert act["FORCE"] == 0.0


def test_failed_self_test_is_permanent(core):
    """A policy self-test error above tolerance at start: FAULT with SELFTEST that enable cannot
    clear; every step gets 0 N."""
    core.init(self_test_error=1e-3)
    assert core.mode == Mode.FAULT
    status = core.enable(0)
    assert status[0].signals["MODE"] == Mode.FAULT and status[0].signals["FAULTS"] & Fault.SELFTEST
    act = only_action(core.step(1, GOOD, 1000))
    assert act["FORCE"] == 0.0 and act["FAULTS"] & Fault.SELFTEST
    core.init(self_test_error=float("nan"))
    assert core.mode == Mode.FAULT


def test_self_test_tolerance_is_the_exports(core):
    """The firmware accepts a self-test result up to the policy's own POLICY_SELF_TEST_TOL
    (common/targets.py SELF_TEST_TOL), not a looser tolerance of its own."""
    core.init(self_test_error=SELF_TEST_TOL * 0.5)
    assert core.mode == Mode.DISABLED
    core.init(self_test_error=SELF_TEST_TOL * 2)
    assert core.mode == Mode.FAULT


def test_c_crc_matches_python(core):
    """fw_crc8 in C equals firmware.codec.crc8 for every id and random payloads."""
    import ctypes

    from firmware.codec import crc8

    rng = np.random.default_rng(1)
    for can_id in (0x10, 0x100, 0x101, 0x102, 0x180, 0x7FF):
        for n in range(8):
            payload = bytes(rng.integers(0, 256, n, dtype=np.uint8))
            buf = (ctypes.c_uint8 * 8).from_buffer_copy(payload.ljust(8, b"\0"))
            assert core.lib.fw_crc8(ctypes.c_uint32(can_id), buf, ctypes.c_uint8(n)) == \
                crc8(can_id, payload)


def test_na_raw_value_is_what_python_sends():
    """NaN in the simulator is sent as the raw "not available" value the DBC names (-2^23)."""
    from firmware.codec import quantize_raw

    assert quantize_raw(np.array([np.nan, np.inf, -np.inf]))[0] == STATE_RAW_NA
