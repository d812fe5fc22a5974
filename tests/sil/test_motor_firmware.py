"""The firmware tier behind the actuator stage (sim/sil/motor_firmware.py): the legged host
firmware over four slcan channels, the harness playing the 12 motors and the IMU / estimator / operator
nodes, in lockstep. Its commands equal the C step's bit for bit on every step and its episodes
are the C tier's; a dropped leg bus, a corrupted motor reply and a missing IMU frame each put
every motor into damping with a latched fault. Short episodes of an untrained seeded actor."""
from __future__ import annotations

import numpy as np
import pytest

from firmware.codec import Mode
from sim.sil.motor_firmware import FirmwareJointTier
from sim.sil.actuated import CJointTier, fly_tier
from tests.firmware.conftest import quadruped_export  # noqa: F401  (a fixture)
from tests.sil.legged_tiers import build_legged, fly_legged

MOTOR, BAD_FRAME, MISSING = 0x200, 0x40, 0x8
FAULT_SCENARIOS = [("silent:HL", MOTOR), ("corrupt_reply", BAD_FRAME | MOTOR),
                   ("no_imu", MISSING)]


@pytest.fixture(scope="module")
def legged(quadruped_export, tmp_path_factory):
    return build_legged(quadruped_export, tmp_path_factory, "firmware", "host/firmware")


def _fly(legged, steps, episodes=1, faults=None):
    res = fly_legged(legged, FirmwareJointTier, steps, episodes, faults)
    return res, res.tier.stats


def test_the_firmware_flies_the_c_tiers_episodes_bit_for_bit(legged):
    system, group, cstep, _export, _binary = legged
    steps = 30
    fw, st = _fly(legged, steps, episodes=2)
    c = fly_tier(system, lambda task, s: CJointTier(cstep), group, 2, seed=5, episode_steps=steps)
    assert st.steps == sum(e.steps for e in fw.episodes) > 0
    assert st.bit_diff_steps == 0 and st.fault_steps == 0, (st.first_diff, st.first_fault)
    for ef, ec in zip(fw.episodes, c.episodes):
        assert ef.steps == ec.steps and np.array_equal(ef.z, ec.z)
        assert ef.success == ec.success
    # bus load from the frames sent: every leg bus carries its motors; the node bus also the
    # node frames, SIM_STEP and FW_STATUS
    legs = system.extras["legs"]
    assert sorted(fw.bus_load) == sorted(legs)
    assert 0.05 < fw.bus_load[legs[1]] < 0.10
    assert fw.bus_load[legs[0]] > fw.bus_load[legs[1]] + 0.08
    assert max(fw.bus_load.values()) < 0.3


@pytest.mark.parametrize("scenario, bits", FAULT_SCENARIOS)
def test_fault_scenarios_put_every_motor_into_damping_and_latch(legged, scenario, bits):
    at = 8
    _res, st = _fly(legged, 20, faults={at: scenario})
    check_damping_latched(st, at, scenario, bits)


def check_damping_latched(st, at: int, scenario: str, bits: int) -> None:
    """From step ``at`` on every answer is FAULT with ``bits``, every frame sent is damping."""
    modes = [m for m, _f, _mm in st.statuses]
    assert modes[:at] == [Mode.RUNNING] * at
    assert all(m == Mode.FAULT for m in modes[at:]) and len(modes) > at + 2
    assert all(f & bits == bits for _m, f, _mm in st.statuses[at:]), st.statuses[at]
    if scenario.startswith("silent"):
        assert st.statuses[at][2] == 0xE00  # HL's motors, joints 9-11
    from firmware.protocols import mit_actuator as mit

    for commands in st.commands[at:]:
        # the silent bus's motors hear nothing; every frame the firmware sent is damping
        for data in (c for c in commands if c):
            cmd = mit.unpack_command(data)
            assert cmd.kp == 0.0 and abs(cmd.kd - 1.0) < 1e-3 and abs(cmd.t_ff) < 0.01
    assert st.first_fault[1] == at


def test_a_wrong_firmware_is_one_line(legged, tmp_path):
    import subprocess
    import sys

    from tests.firmware.conftest import ROOT

    _system, _group, _cstep, export, _binary = legged
    run = export.parent / "quad"
    proc = subprocess.run([sys.executable, "-m", "sim.sil", str(run), "--policy-dir",
                           str(export), "--firmware", str(tmp_path / "none")], cwd=ROOT,
                          capture_output=True, text=True, timeout=300,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "no firmware binary" in proc.stderr
