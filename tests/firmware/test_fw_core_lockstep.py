"""The firmware core's two clocks (fw_core.h): in lockstep its watchdog counts SIM_STEP's
SIM_TIME and nothing else, so host time (a stalled process) cannot trip it and a simulated gap
trips it at the same step every run; a step whose LOCKSTEP flag disagrees with the core's clock
gets the safe action and CLOCK. Driven frame by frame with an explicit host clock."""
from __future__ import annotations

import pytest

from firmware.codec import Fault, Mode
from tests.firmware.test_fw_core_safety import GOOD, GOOD_FORCE, action_for, only_action

TIMEOUT_US = 50_000
DT_US = 1e6 / 60


def sim_time(step: int) -> int:
    return int(round(step * DT_US))


@pytest.fixture
def lockstep_core(core):
    core.init(timeout_us=TIMEOUT_US, lockstep=True)
    return core


def test_host_time_does_not_count_in_lockstep(lockstep_core):
    """Seconds of host time between lockstep steps (a stopped simulator or firmware) are no
    timeout: 200 steps 60 Hz apart in simulated time, 2.5 s apart in host time, all normal."""
    core = lockstep_core
    core.enable(0)
    for seq in range(1, 201):
        host = seq * 2_500_000
        core.tick(host)
        act = only_action(core.step(seq, GOOD, host, sim_time_us=sim_time(seq)))
        assert act["FAULTS"] == 0
    assert core.mode == Mode.RUNNING and core.counters.timeouts == 0


def trip_step(core, first_missing: int, *, drop_steps: bool) -> int:
    """Good steps 1 .. first_missing-1, then steps without state (or, with ``drop_steps``, no
    frames at all but every 4th SIM_STEP) until the watchdog trips; returns the SEQ of the first
    answer with TIMEOUT. Host time is the same at every frame."""
    core.enable(0)
    for seq in range(1, first_missing):
        assert only_action(core.step(seq, GOOD, 0, sim_time_us=sim_time(seq)))["FAULTS"] == 0
    for seq in range(first_missing, first_missing + 50):
        if drop_steps and seq % 4:
            continue
        frames = core.step(seq, None, 0, sim_time_us=sim_time(seq))
        act = action_for(frames, seq)
        if act["FAULTS"] & Fault.TIMEOUT:
            assert act["FORCE"] == 0.0 and core.mode == Mode.FAULT
            return seq
        assert act["FAULTS"] == Fault.MISSING
    raise AssertionError("the lockstep watchdog never tripped")


@pytest.mark.parametrize("drop_steps", [False, True], ids=["missing state", "missing SIM_STEPs"])
def test_simulated_gap_trips_at_the_same_step(lockstep_core, drop_steps):
    """Simulated time advancing without a valid state trips the watchdog at the first SIM_STEP
    whose SIM_TIME is more than the timeout past the last valid state, every run."""
    core = lockstep_core
    last_valid = 9
    want = next(s for s in range(last_valid + 1, 100) if (not drop_steps or s % 4 == 0)
                and sim_time(s) - sim_time(last_valid) > TIMEOUT_US)
    assert [trip_step(core, last_valid + 1, drop_steps=drop_steps) for _ in range(3)] == [want] * 3


def test_enable_restarts_the_simulated_clock(lockstep_core):
    """After enable, the next SIM_STEP's time is the clock's new start (a new episode may restart
    at 0 after a long one), and the watchdog counts from there."""
    core = lockstep_core
    core.enable(0)
    core.step(1, GOOD, 0, sim_time_us=600_000_000)
    core.enable(0)
    assert only_action(core.step(2, GOOD, 0, sim_time_us=0))["FAULTS"] == 0
    assert only_action(core.step(3, GOOD, 0, sim_time_us=TIMEOUT_US))["FAULTS"] == 0
    act = action_for(core.step(4, GOOD, 0, sim_time_us=2 * TIMEOUT_US + 1), 4)
    assert act["FAULTS"] & Fault.TIMEOUT


def test_simulated_clock_never_goes_back(lockstep_core):
    """A SIM_STEP with an older SIM_TIME does not rewind the clock, so it cannot postpone the
    watchdog."""
    core = lockstep_core
    core.enable(0)
    core.step(1, GOOD, 0, sim_time_us=0)
    core.step(2, None, 0, sim_time_us=TIMEOUT_US)
    core.step(3, None, 0, sim_time_us=1000)
    act = action_for(core.step(4, None, 0, sim_time_us=TIMEOUT_US + 1), 4)
    assert act["FAULTS"] & Fault.TIMEOUT


@pytest.mark.parametrize("core_lockstep", [True, False], ids=["lockstep core", "real-time core"])
def test_clock_mismatch_gives_safe_action(core, core_lockstep):
    """A step whose LOCKSTEP flag disagrees with the core's clock: 0 N and CLOCK, the previous
    action forgotten; the next matching step runs the policy."""
    core.init(timeout_us=TIMEOUT_US, lockstep=core_lockstep)
    core.enable(0)
    act = only_action(core.step(1, GOOD, 1000, lockstep=not core_lockstep))
    assert act["FORCE"] == 0.0 and act["FAULTS"] == Fault.CLOCK
    assert core.prev_action == 0.0
    act = only_action(core.step(2, GOOD, 2000))
    assert act["FORCE"] == GOOD_FORCE and act["FAULTS"] == 0


def test_mismatched_steps_feed_no_watchdog(core):
    """A lockstep core fed only real-time steps has no clock to advance, so it cannot time out,
    and it never runs the policy either: every answer is 0 N with CLOCK."""
    core.init(timeout_us=TIMEOUT_US, lockstep=True)
    core.enable(0)
    for seq in range(1, 20):
        act = only_action(core.step(seq, GOOD, seq * 1_000_000, lockstep=False))
        assert act["FORCE"] == 0.0 and act["FAULTS"] == Fault.CLOCK
    assert core.counters.timeouts == 0


def test_real_time_core_ignores_sim_time(core):
    """In real time SIM_TIME is informational: the host clock trips the watchdog whatever
    SIM_TIME says (the board's behaviour)."""
    core.init(timeout_us=TIMEOUT_US)
    core.enable(0)
    core.step(1, GOOD, 1000, sim_time_us=0)
    act = action_for(core.step(2, GOOD, 1000 + TIMEOUT_US + 1, sim_time_us=1), 2)
    assert act["FAULTS"] & Fault.TIMEOUT
