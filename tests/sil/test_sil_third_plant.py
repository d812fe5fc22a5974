"""A third plant from the test tree (tests/plants/pendulum.py, no LINK of its own) gets its CAN
link, its host firmware and a lockstep SIL flight from the generic path alone: an untrained
actor of it is exported, ``make firmware`` generates the pendulum's link from the system
definition and builds the unchanged core on it, and the harness flies it over slcan."""
from __future__ import annotations

import subprocess
import sys

import numpy as np

from firmware.codec import Codec
from sim.sil.harness import SilConfig, run_sil
from tests.firmware.conftest import ROOT, make
from training.untrained_run import make_run

NAME = "tests.plants.pendulum"


def test_pendulum_firmware_flies_over_can_bit_identical_to_c(tmp_path):
    run = make_run(tmp_path / "pend", hidden=(8,), group="none", seed=2, system=NAME)
    export = tmp_path / "export" / "pend"
    proc = subprocess.run([sys.executable, "-m", "export", str(run), "--out", str(export),
                           "--no-cost", "--quiet"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    build = tmp_path / "fw"
    make("firmware", POLICY_DIR=str(export), FW_BUILD=str(build))
    link = build / "pend" / "link"
    dbc = (link / "tinypolicy.dbc").read_text()
    assert "BO_ 256 SIM_STATE_0: 8 SIM" in dbc and "BO_ 257 SIM_STEP: 8 SIM" in dbc
    assert "TPLINK_STATE_DIM 2u" in (link / "tplink.h").read_text()

    cfg = SilConfig(run_dir=run, policy_dir=export, firmware=build / "pend/host/firmware",
                    episodes=2, episode_steps=25, tiers=("c", "firmware"), out=tmp_path / "sil")
    runs, rows = run_sil(cfg)
    rows = {r.name: r for r in rows}
    assert runs["firmware"].steps == runs["c"].steps == 50
    assert rows["firmware"].c_bit_mismatches == 0
    for a, b in zip(runs["firmware"].episodes, runs["c"].episodes):
        assert np.array_equal(a.commands, b.commands) and np.array_equal(a.states, b.states)
        assert (a.faults == 0).all()
    # the actions were not all one clipped value: the check compares real policy outputs
    actions = np.concatenate([e.commands for e in runs["firmware"].episodes])
    assert len(np.unique(actions)) > 5
    # the harness spoke the pendulum's link, not the cartpole's
    assert Codec.for_system(NAME).state_signals == (("SIM_STATE_0", "THETA"),
                                                    ("SIM_STATE_0", "THETA_DOT"))
    assert rows["firmware"].frames["sent"]["SIM_STATE_0"] == 50
