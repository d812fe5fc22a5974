"""Fault injection through the harness against the firmware over CAN (50 ms watchdog): each
scenario's expected behaviour (sim/sil/faults.py) is what the firmware does."""
from __future__ import annotations

import pytest

from sim.sil.harness import SilConfig, fault_report

NAMES = [
    "drop one frame", "drop the step frame", "drop k=3 steps", "drop all", "delay < timeout",
    "delay > timeout", "duplicate", "reorder", "corrupt byte", "NaN state", "out-of-range state",
    "unknown ids"]


@pytest.fixture(scope="module")
def outcomes(sil_run_dir, sil_export, sil_firmware):
    cfg = SilConfig(run_dir=sil_run_dir, policy_dir=sil_export, firmware=sil_firmware)
    return {o.name: o for o in fault_report(cfg, timeout_ms=50)}


def test_every_scenario_is_covered(outcomes):
    """The scenario list is the one this test checks (drop one/k/all, delay, duplicate, reorder,
    corrupt, NaN, out of range, unknown ids)."""
    assert list(outcomes) == NAMES


@pytest.mark.parametrize("name", NAMES)
def test_fault_behaviour(outcomes, name):
    """The firmware answers the injected fault as expected (see the scenario's 'expected')."""
    o = outcomes[name]
    assert o.ok, f"{name}: expected {o.expected}; observed {o.observed}"
