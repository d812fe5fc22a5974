"""Issue 9's proof that load cannot change a lockstep SIL result: the same seeded episodes
(a) undisturbed, (b) with the harness and, separately, the firmware process stopped for 2 s
(SIGSTOP/SIGCONT) at three points mid-episode, (c) with every core busy, give bit-identical
summary.json results (commands, states, success, faults, frame counters: everything but the
timing fields), with 0 firmware-vs-C bit differences in each. A control run shows the test can
fail: the same harness stop in real-time mode trips the firmware's wall-clock watchdog.

The stops happen at fixed steps (a hook of the harness), so nothing here depends on timing."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from sim.sil.report import TIMING_FIELDS
from tests.firmware.conftest import ROOT

POINTS = [(0, 40), (1, 80), (2, 20)]


def fly(sil_run_dir, sil_export, sil_firmware, out, *args, points=POINTS
        ) -> tuple[int, dict, list]:
    proc = subprocess.run(
        [sys.executable, "-m", "tests.sil.disturbed_run", str(sil_run_dir), str(sil_export),
         str(sil_firmware), str(out), "--points", ",".join(f"{e}:{s}" for e, s in points),
         *args], cwd=ROOT, capture_output=True, text=True, timeout=600,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode in (0, 1), proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    return proc.returncode, summary, json.loads((out / "disturbances.json").read_text())


def results(summary: dict) -> dict:
    """summary.json without the machine-dependent fields."""
    tiers = [{k: v for k, v in t.items() if k not in TIMING_FIELDS} for t in summary["tiers"]]
    return {**summary, "tiers": tiers}


@pytest.fixture(scope="module")
def baseline(sil_run_dir, sil_export, sil_firmware, tmp_path_factory):
    rc, summary, _ = fly(sil_run_dir, sil_export, sil_firmware, tmp_path_factory.mktemp("calm"))
    assert rc == 0
    return summary


@pytest.mark.parametrize("stop", ["harness", "firmware"])
def test_stopped_process_changes_nothing(baseline, sil_run_dir, sil_export, sil_firmware,
                                         tmp_path, stop):
    """Stopping the harness or the firmware for 2 s at three points mid-episode: the results are
    bit-identical to the undisturbed run and the firmware matches the C tier bit for bit."""
    rc, summary, done = fly(sil_run_dir, sil_export, sil_firmware, tmp_path, "--stop", stop)
    assert [(d["episode"], d["step"]) for d in done] == POINTS
    assert rc == 0
    assert results(summary) == results(baseline)
    firmware = next(t for t in summary["tiers"] if t["name"] == "firmware")
    assert firmware["c_bit_mismatches"] == 0 and firmware["fault_steps"] == 0


def test_busy_cores_change_nothing(baseline, sil_run_dir, sil_export, sil_firmware, tmp_path):
    """With one busy loop per core running beside it, the run's results are bit-identical."""
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
               for _ in range(os.cpu_count() or 2)]
    try:
        rc, summary, _ = fly(sil_run_dir, sil_export, sil_firmware, tmp_path)
    finally:
        for p in burners:
            p.kill()
            p.wait()
    assert rc == 0
    assert results(summary) == results(baseline)


def test_real_time_mode_is_not_immune(sil_run_dir, sil_export, sil_firmware, tmp_path):
    """Control: in real-time mode (a 1.5 s wall-clock watchdog, longer than any stall of a busy
    machine) a 2 s harness stop trips the watchdog at the stopped step, and the run fails; so the
    lockstep runs above pass because of lockstep, not because the stop went unnoticed."""
    rc, summary, done = fly(sil_run_dir, sil_export, sil_firmware, tmp_path, "--stop", "harness",
                            "--realtime", points=POINTS[:1])
    assert len(done) == 1 and rc == 1
    firmware = next(t for t in summary["tiers"] if t["name"] == "firmware")
    first = next(i for i, e in enumerate(firmware["per_episode"]) if e["fault_steps"])
    assert (first, firmware["per_episode"][first]["first_fault_step"]) == POINTS[0]
    assert firmware["per_episode"][first]["first_fault_bits"] & 0x01  # TIMEOUT
