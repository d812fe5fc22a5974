"""The robot's motor controllers, as the SIL plays them: each decodes its command frames exactly
as an MIT-protocol actuator does (the fixed-point quantisation of targets and gains included),
applies tau = kp (p_des - p) + kd (v_des - v) + t_ff at every physics step with the latest
command, saturates the torque at the actuator's limit, and answers with its quantised state.

Like the real controller it starts outside motor mode (zero torque, replies still sent), enters
it on the special frame FF..FC, leaves it on FF..FD, and zeroes its position on FF..FE. The PD
runs in float32, as on the motor controller's microcontroller.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from firmware.protocols import mit_actuator as mit

F32 = np.float32


@dataclass
class MotorBank:
    """Every motor of the robot; motor ``i`` is ``(bus, motor_id)`` = ``addresses[i]``."""

    addresses: list[tuple[str, int]]
    torque_limit: np.ndarray
    """N m per motor; the wire's own limit (18 N m) applies on top"""
    ranges: mit.Ranges = mit.Ranges()
    enabled: np.ndarray = field(init=False)
    zero: np.ndarray = field(init=False)
    command: np.ndarray = field(init=False)
    """(n, 5) float32: p_des, v_des, kp, kd, t_ff as decoded"""
    rejected: int = field(init=False, default=0)

    def __post_init__(self):
        n = len(self.addresses)
        self.index = {addr: i for i, addr in enumerate(self.addresses)}
        self.enabled = np.zeros(n, dtype=bool)
        self.zero = np.zeros(n, dtype=F32)
        self.command = np.zeros((n, 5), dtype=F32)
        self.torque_limit = np.minimum(np.asarray(self.torque_limit, F32), F32(self.ranges.torque.hi))

    def receive(self, bus: str, arbitration_id: int, data: bytes, position: np.ndarray) -> int | None:
        """Handle one frame on ``bus``; returns the index of the motor that must answer, or None
        (a frame for no motor of this bank, or a malformed one: counted in ``rejected``)."""
        i = self.index.get((bus, arbitration_id))
        if i is None:
            return None
        data = bytes(data)
        if data == mit.ENTER_MOTOR_MODE:
            self.enabled[i] = True
        elif data == mit.EXIT_MOTOR_MODE:
            self.enabled[i] = False
            self.command[i] = 0.0
        elif data == mit.ZERO_POSITION:
            self.zero[i] = F32(position[i])
        else:
            try:
                cmd = mit.unpack_command(data, self.ranges)
            except mit.ProtocolError:
                self.rejected += 1
                return None
            self.command[i] = [cmd.p_des, cmd.v_des, cmd.kp, cmd.kd, cmd.t_ff]
        return i

    def torque(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """The torque every motor applies now (float32 PD on the latest commands, saturated)."""
        p = np.asarray(position, F32) - self.zero
        v = np.asarray(velocity, F32)
        c = self.command
        tau = c[:, 2] * (c[:, 0] - p) + c[:, 3] * (c[:, 1] - v) + c[:, 4]
        tau = np.clip(tau, -self.torque_limit, self.torque_limit)
        return np.where(self.enabled, tau, F32(0.0)).astype(F32)

    def reply(self, i: int, position: np.ndarray, velocity: np.ndarray, torque: np.ndarray) -> bytes:
        """Motor ``i``'s answer: its id and quantised position (from its zero), velocity, torque."""
        return mit.pack_reply(mit.MotorReply(self.addresses[i][1], float(F32(position[i]) - self.zero[i]),
                                             float(velocity[i]), float(torque[i])), self.ranges)
