"""The simulated MIT-protocol motor controllers: what a command frame makes a motor do."""
import numpy as np
import pytest

from firmware.protocols import mit_actuator as mit
from sim.sil.motors import MotorBank

F32 = np.float32


def bank(limit=17.0):
    addrs = [(f"leg{leg}", m) for leg in range(4) for m in mit.MOTOR_IDS]
    return MotorBank(addrs, np.full(len(addrs), limit))


def test_no_torque_until_motor_mode_then_the_quantised_pd_law():
    b = bank()
    q, qd = np.zeros(12, F32), np.zeros(12, F32)
    cmd = mit.MotorCommand(0.3, 0.0, 20.0, 0.5, 0.1)
    assert b.receive("leg1", 2, mit.pack_command(cmd), q) == 4
    assert not b.torque(q, qd).any()  # not in motor mode: a command alone moves nothing
    b.receive("leg1", 2, mit.ENTER_MOTOR_MODE, q)
    tau = b.torque(q, qd)
    d = mit.quantize(cmd)
    # hand-worked on the decoded values: kp (p_des - 0) + kd (0 - 0) + t_ff
    assert tau[4] == F32(F32(d.kp) * (F32(d.p_des) - F32(0)) + F32(d.kd) * (F32(d.v_des) - F32(0)) + F32(d.t_ff))
    assert tau[4] == pytest.approx(20 * 0.3 + 0.1, abs=0.2)  # the quantisation's size
    assert np.count_nonzero(tau) == 1


def test_saturation_damping_exit_and_zero():
    b = bank(limit=5.0)
    q, qd = np.zeros(12, F32), np.zeros(12, F32)
    b.receive("leg0", 1, mit.ENTER_MOTOR_MODE, q)
    b.receive("leg0", 1, mit.pack_command(mit.MotorCommand(10.0, 0, 500, 0, 0)), q)
    assert b.torque(q, qd)[0] == F32(5.0)
    b.receive("leg0", 1, mit.pack_command(mit.MotorCommand(0, 0, 0, 2.0, 0)), q)  # damping mode
    qd[0] = 1.0
    # zero does not travel as zero: v_des 0 -> 2047 -> -0.0159 rad/s, t_ff 0 -> -0.0044 N m, kd
    # 2.0 -> 1.9988, so tau = 1.9988 (-0.0159 - 1) - 0.0044 = -2.036
    assert b.torque(q, qd)[0] == pytest.approx(-2.036, abs=1e-3)
    q[0] = 0.7
    b.receive("leg0", 1, mit.ZERO_POSITION, q)
    reply = mit.unpack_reply(b.reply(0, q, qd, b.torque(q, qd)))
    assert reply.motor_id == 1 and reply.position == pytest.approx(0.0, abs=4e-4)
    b.receive("leg0", 1, mit.EXIT_MOTOR_MODE, q)
    assert b.torque(q, qd)[0] == 0.0


def test_frames_for_other_motors_or_malformed_are_not_applied():
    b = bank()
    q = np.zeros(12, F32)
    assert b.receive("leg0", 9, mit.ENTER_MOTOR_MODE, q) is None
    assert b.receive("leg5", 1, mit.ENTER_MOTOR_MODE, q) is None
    assert b.receive("leg0", 1, b"\x00" * 7, q) is None and b.rejected == 1
    assert not b.enabled.any()
