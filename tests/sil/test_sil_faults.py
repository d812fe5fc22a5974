"""Fault injection through the harness against the firmware over CAN, in both modes: each
scenario's expected behaviour (sim/sil/faults.py) is what the firmware does. In lockstep (the
board's 50 ms, in simulated time) the watchdog trips at the same step every run and ignores
wall-clock stalls; in real time it trips on the wall clock as on a board, tested with 250 ms so
that a stall of a busy machine (not the scenario) rarely reaches it."""
from __future__ import annotations

import pytest

from sim.sil.harness import SilConfig, fault_report

COMMON = ["drop one frame", "drop the step frame", "drop steps within the timeout"]
TAIL = ["duplicate", "reorder", "corrupt byte", "NaN state", "out-of-range state", "unknown ids"]
NAMES = {
    "lockstep": COMMON + ["missing state, simulated gap", "missing SIM_STEPs, simulated gap",
                          "wall-clock stall", "real-time step"] + TAIL,
    "realtime": COMMON + ["drop all", "delay < timeout", "delay > timeout", "lockstep step"] + TAIL,
}


@pytest.fixture(scope="module", params=list(NAMES))
def outcomes(request, sil_run_dir, sil_export, sil_firmware):
    cfg = SilConfig(run_dir=sil_run_dir, policy_dir=sil_export, firmware=sil_firmware,
                    lockstep=request.param == "lockstep")
    timeout_ms = 50 if request.param == "lockstep" else 250
    return request.param, {o.name: o for o in fault_report(cfg, timeout_ms=timeout_ms)}


def test_every_scenario_is_covered(outcomes):
    """The scenario list of each mode is the one this test checks."""
    mode, found = outcomes
    assert list(found) == NAMES[mode]


@pytest.mark.parametrize("index", range(len(NAMES["lockstep"])))
def test_fault_behaviour(outcomes, index):
    """The firmware answers the injected fault as expected (see the scenario's 'expected')."""
    mode, found = outcomes
    o = found[NAMES[mode][index]]
    assert o.ok, f"{mode} {o.name}: expected {o.expected}; observed {o.observed}"
