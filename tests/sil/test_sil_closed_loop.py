"""A short closed-loop SIL run of each tier (torch, in-process C, firmware over CAN) on the
``sil_run_dir`` policy, and the harness's loud failure when the firmware stops answering."""
from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest

from sim.sil.harness import SilConfig, open_firmware_tier, run_sil
from sim.sil.link import SilTimeout
from sim.sil.report import check_targets, verdict

EPISODES, STEPS = 4, 150


@pytest.fixture(scope="module")
def sil(sil_run_dir, sil_export, sil_firmware, tmp_path_factory):
    out = tmp_path_factory.mktemp("sil_out")
    cfg = SilConfig(run_dir=sil_run_dir, policy_dir=sil_export, firmware=sil_firmware,
                    episodes=EPISODES, episode_steps=STEPS, out=out)
    runs, rows = run_sil(cfg)
    return runs, {r.name: r for r in rows}, out


def test_tiers_agree(sil):
    """Every step: C and firmware actions equal torch's on the same observation within 1e-5; the
    firmware reproduces the in-process C bit for bit; success rates agree within 1 point
    (check_targets without the loop-rate targets, which are wall-clock)."""
    _, rows, _ = sil
    assert check_targets(list(rows.values()), rates=False) == []
    assert verdict(list(rows.values())) == []
    assert rows["firmware"].c_bit_mismatches == 0


def test_tiers_fly_the_same_episodes(sil):
    """The three tiers start from the same seeded states and, being equal step for step, run the
    same number of steps; the firmware tier's trajectory equals the C tier's exactly."""
    runs, _, _ = sil
    for name in ("c", "firmware"):
        assert [e.steps for e in runs[name].episodes] == [e.steps for e in runs["torch"].episodes]
        for a, b in zip(runs[name].episodes, runs["torch"].episodes):
            np.testing.assert_array_equal(a.initial, b.initial)
    for a, b in zip(runs["firmware"].episodes, runs["c"].episodes):
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.commands, b.commands)
    assert max(np.abs(e.commands).max() for e in runs["c"].episodes) <= 4.0


def test_frame_counters(sil):
    """One SIM_STEP and two state frames out and one FW_ACTION back per step, nothing rejected
    on either side, no fault bit on any step."""
    runs, rows, _ = sil
    frames, steps = rows["firmware"].frames, runs["firmware"].steps
    assert frames["sent"]["SIM_STEP"] == frames["sent"]["SIM_STATE_POS"] == steps
    assert frames["received"]["FW_ACTION"] == steps
    assert frames["rejected"] == {}
    status = frames["firmware_status"]
    assert (status["REJECTED_SEQ"], status["UNKNOWN_ID"], status["BAD_FRAME"],
            status["MISSING_STATE"]) == (0, 0, 0, 0)
    assert all((e.faults == 0).all() for e in runs["firmware"].episodes)


def test_outputs_written(sil):
    """summary.json has one row per tier; the CAN log (BLF) and the trajectory PNG exist."""
    import can

    _, _, out = sil
    summary = json.loads((out / "summary.json").read_text())
    assert [t["name"] for t in summary["tiers"]] == ["torch", "c", "firmware"]
    assert (out / "trajectories.png").stat().st_size > 10_000
    logged = list(can.BLFReader(str(out / "can.blf")))
    assert {m.arbitration_id for m in logged} >= {0x100, 0x101, 0x102, 0x180, 0x181}


def test_harness_fails_loudly_when_firmware_stops(sil_run_dir, sil_export, sil_firmware):
    """A firmware that stops answering makes the harness raise SilTimeout naming the missing frame
    and SEQ, after the wall-clock limit, instead of hanging."""
    cfg = SilConfig(run_dir=sil_run_dir, policy_dir=sil_export, firmware=sil_firmware,
                    answer_timeout_s=0.2)
    tier = open_firmware_tier(cfg, None)
    try:
        tier.reset()
        os.kill(tier.process.proc.pid, signal.SIGSTOP)
        with pytest.raises(SilTimeout, match=r"no FW_ACTION for SEQ 1 within 0.2 s"):
            tier.act(np.zeros(4), np.zeros(4, np.float32))
    finally:
        os.kill(tier.process.proc.pid, signal.SIGCONT)
        tier.close()
