"""The simulator's side of the CAN link, rendered from a system's DBC by cantools.

The DBC is the one definition of the messages, generated from the system definition by
``firmware.gen_link`` (the cartpole's is committed as ``firmware/tinypolicy.dbc``); the
firmware's C codec is rendered from the same text. ``Codec.for_system(name)`` is the link of
any system, ``Codec()`` the cartpole's. This module adds what a DBC cannot say: the
CRC-8 that ends each protected frame, the "not available" raw value of the state signals, and
the quantisation that the simulator applies before sending, so that every SIL tier can be fed
exactly the values that the firmware decodes.
"""
from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import can
import cantools
import numpy as np

DBC_PATH = Path(__file__).with_name("tinypolicy.dbc")

STATE_SCALE = 2.0**-16
"""resolution of the state signals (m, rad, m/s, rad/s); exact in float32 for |raw| < 2^24"""
STATE_RAW_NA = -(1 << 23)
"""raw value meaning not available / non-finite (the J1939 idea of an error indicator)"""
STATE_RAW_MAX = (1 << 23) - 1
FRAME_SIGNALS = ("SEQ8", "SEQ", "FAULTS", "CRC")
"""signals of the state and action frames that are not state or action entries"""


def is_protected(name: str) -> bool:
    """Messages whose last byte is the CRC: every SIM frame and the action frames."""
    return name.startswith("SIM_") or name.startswith("FW_ACTION")


class Command(enum.IntEnum):
    ENABLE = 1
    DISABLE = 2


class Mode(enum.IntEnum):
    DISABLED = 0
    RUNNING = 1
    FAULT = 2


class Fault(enum.IntFlag):
    """FW_STATUS / FW_ACTION fault bits (the DBC's comment on FW_STATUS.FAULTS)."""

    TIMEOUT = 1 << 0
    NONFINITE = 1 << 1
    RANGE = 1 << 2
    MISSING = 1 << 3
    POLICY = 1 << 4
    SELFTEST = 1 << 5
    BAD_FRAME = 1 << 6
    CLOCK = 1 << 7


class LinkError(ValueError):
    """A frame that the simulator cannot use; the message is one line naming frame and problem."""


def _crc8_bitwise(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


_CRC8_TABLE = bytes(_crc8_bitwise(bytes([i ^ 0xFF])) ^ 0xFF for i in range(256))
"""one step of the bitwise CRC per byte value: the SIL encodes and checks 5 frames a step"""


def crc8_j1850(data: bytes) -> int:
    """CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected (table-driven).

    >>> hex(crc8_j1850(b"123456789"))  # the catalogued check value of CRC-8/SAE-J1850
    '0x4b'
    """
    crc = 0xFF
    for byte in data:
        crc = _CRC8_TABLE[crc ^ byte]
    return crc ^ 0xFF


def crc8(can_id: int, payload: bytes) -> int:
    """The link's frame CRC: CRC-8/SAE-J1850 over [id low byte, id high byte, payload]."""
    return crc8_j1850(bytes((can_id & 0xFF, (can_id >> 8) & 0xFF)) + bytes(payload))


def quantize_raw(state: np.ndarray) -> np.ndarray:
    """Raw int24 values of the state signals: round half to even (as cantools), saturated,
    ``STATE_RAW_NA`` for NaN and infinities."""
    state = np.asarray(state, dtype=np.float64)
    finite = np.isfinite(state)
    raw = np.rint(np.where(finite, state, 0.0) / STATE_SCALE)
    raw = np.clip(raw, -STATE_RAW_MAX, STATE_RAW_MAX).astype(np.int64)
    return np.where(finite, raw, STATE_RAW_NA)


def quantize_state(state: np.ndarray) -> np.ndarray:
    """The float32 state that the firmware decodes from the frames of ``state`` (NaN where the
    raw value is "not available"). Exact: raw * 2^-16 needs at most 24 significant bits."""
    state = np.asarray(state, dtype=np.float64)
    if state.ndim == 1:  # the SIL loop's per-step call: scalar Python is 5x faster here
        return np.array([_quantize_one(v) for v in state.tolist()], dtype=np.float32)
    raw = quantize_raw(state)
    return np.where(raw == STATE_RAW_NA, np.nan, raw * STATE_SCALE).astype(np.float32)


def _raw_one(v: float) -> int:
    """quantize_raw of one value."""
    if not math.isfinite(v):
        return STATE_RAW_NA
    raw = round(v / STATE_SCALE)  # Python rounds half to even, as np.rint and cantools
    return max(-STATE_RAW_MAX, min(STATE_RAW_MAX, raw))


def _quantize_one(v: float) -> float:
    if not math.isfinite(v):
        return math.nan
    return _raw_one(v) * STATE_SCALE


@dataclass(frozen=True)
class Decoded:
    name: str
    signals: dict


class _Layout:
    """Pack and unpack one message's raw signal values as cantools does, without its per-call
    checks: the SIL encodes three frames and decodes two every step. Little-endian signals
    only (the link's DBC has no other); tests/firmware compares it with cantools."""

    def __init__(self, message):
        self.length = message.length
        self.signals = []
        for sig in message.signals:
            if sig.byte_order != "little_endian":
                raise LinkError(f"{message.name}.{sig.name}: only little-endian signals")
            identity = sig.scale == 1 and sig.offset == 0
            self.signals.append((sig.name, sig.start, sig.length, (1 << sig.length) - 1,
                                 sig.is_signed, sig.is_float, identity, sig.scale, sig.offset))

    def encode(self, raw: dict) -> bytes:
        word = 0
        for name, start, length, mask, _signed, is_float, *_ in self.signals:
            value = raw[name]
            if is_float:
                value = int.from_bytes(struct.pack("<f", value), "little")
            word |= (int(value) & mask) << start
        return word.to_bytes(self.length, "little")

    def decode(self, data: bytes) -> dict:
        word = int.from_bytes(data, "little")
        out = {}
        for name, start, length, mask, signed, is_float, identity, scale, offset in self.signals:
            value = (word >> start) & mask
            if is_float:
                value = struct.unpack("<f", value.to_bytes(4, "little"))[0]
            elif signed and value >> (length - 1):
                value -= 1 << length
            out[name] = value if identity else value * scale + offset
        return out


class Codec:
    """Encode the simulator's frames and decode the firmware's, with CRC and length checks."""

    def __init__(self, dbc_path: Path = DBC_PATH, *, db: cantools.database.Database | None = None):
        self.db = _load(str(dbc_path)) if db is None else db
        self.msg = {m.name: m for m in self.db.messages}
        self.by_id = {m.frame_id: m for m in self.db.messages}
        self.ids = {m.name: m.frame_id for m in self.db.messages}
        self.layout = {m.name: _Layout(m) for m in self.db.messages}
        self.protected = {m.name for m in self.db.messages if is_protected(m.name) or any(
            sig.name == "CRC" and sig.start == 8 * m.length - 8 for sig in m.signals)}
        """messages ending in the CRC: the cartpole link's SIM_* and FW_ACTION*, any CRC signal"""
        by_id = sorted(self.db.messages, key=lambda m: m.frame_id)
        self.state_signals = tuple(
            (m.name, sig.name) for m in by_id if m.name.startswith("SIM_STATE")
            for sig in sorted(m.signals, key=lambda g: g.start) if sig.name not in FRAME_SIGNALS)
        """where each entry of the measured state travels, in state order (frame id, start bit)"""
        self.action_signals = tuple(
            (m.name, sig.name) for m in by_id if m.name.startswith("FW_ACTION")
            for sig in m.signals if sig.name not in FRAME_SIGNALS)
        """(action frame, signal) per action entry"""
        self._state_frames = [(m.name, [sig.name for sig in sorted(m.signals, key=lambda g: g.start)
                                        if sig.name not in FRAME_SIGNALS])
                              for m in by_id if m.name.startswith("SIM_STATE")]
        for message, signal in self.state_signals:
            if self.msg[message].get_signal_by_name(signal).scale != STATE_SCALE:
                raise LinkError(f"{dbc_path}: {message}.{signal} scale is not 2^-16")

    @classmethod
    def for_system(cls, system_name: str) -> "Codec":
        """The policy-action link of ``system_name``, from the DBC that firmware.gen_link generates
        for it (a link with an actuator protocol has its own: ``firmware.link_actuators``)."""
        return _for_system(system_name)

    # -- encoding ----------------------------------------------------------------------------
    def frame(self, name: str, signals: dict, *, crc_ok: bool = True) -> can.Message:
        """One frame from raw signal values; the CRC is filled in (wrongly when not crc_ok)."""
        message = self.msg[name]
        if name in self.protected:
            signals = {**signals, "CRC": 0}
        data = bytearray(self.layout[name].encode(signals))
        if name in self.protected:
            data[-1] = crc8(message.frame_id, bytes(data[:-1])) ^ (0 if crc_ok else 0x5A)
        return can.Message(arbitration_id=message.frame_id, data=bytes(data),
                           is_extended_id=False)

    def state_frames(self, seq: int, state: np.ndarray) -> list[can.Message]:
        """The state frames of a measured state (physical units, float64), in id order."""
        raw = iter([_raw_one(v) for v in np.asarray(state, dtype=np.float64).tolist()])
        seq8 = seq & 0xFF
        return [self.frame(name, {**{sig: next(raw) for sig in sigs}, "SEQ8": seq8})
                for name, sigs in self._state_frames]

    def action_value(self, signals: dict) -> np.float32:
        """The action entry of a one-action system's decoded FW_ACTION."""
        return np.float32(signals[self.action_signals[0][1]])

    def step_frame(self, seq: int, sim_time_us: int, lockstep: bool = False) -> can.Message:
        """SIM_STEP; with ``lockstep`` its SIM_TIME is the clock of a lockstep firmware."""
        return self.frame("SIM_STEP", {"SEQ": seq & 0xFFFF, "SIM_TIME": sim_time_us & 0xFFFFFFFF,
                                       "LOCKSTEP": int(lockstep), "RESERVED": 0})

    def command_frame(self, command: Command) -> can.Message:
        return self.frame("SIM_COMMAND", {"COMMAND": int(command)})

    # -- decoding ----------------------------------------------------------------------------
    def decode(self, msg: can.Message) -> Decoded:
        """Signals of a frame in physical units; LinkError (one line) on anything unusable."""
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            raise LinkError(f"frame 0x{msg.arbitration_id:X}: not a classic 11-bit data frame")
        message = self.by_id.get(msg.arbitration_id)
        if message is None:
            raise LinkError(f"frame 0x{msg.arbitration_id:03X}: unknown id")
        data = bytes(msg.data)
        if len(data) != message.length:
            raise LinkError(f"frame 0x{message.frame_id:03X} {message.name}: length {len(data)}, "
                            f"expected {message.length}")
        if message.name in self.protected:
            want = crc8(message.frame_id, data[:-1])
            if data[-1] != want:
                raise LinkError(f"frame 0x{message.frame_id:03X} {message.name}: CRC 0x{data[-1]:02X}, "
                                f"expected 0x{want:02X} (corrupted frame)")
        return Decoded(message.name, self.layout[message.name].decode(data))


@lru_cache(maxsize=4)
def _load(path: str) -> cantools.database.Database:
    return cantools.database.load_file(path)


@lru_cache(maxsize=8)
def _for_system(system_name: str) -> Codec:
    from firmware.link_policy import PolicyLink
    from plants.link import link_of

    try:
        system, link = link_of(system_name)
        if link.actuator_protocol is not None:
            raise ValueError(f"system {system_name!r}: its link speaks actuator protocol "
                             f"{link.actuator_protocol!r}, not policy-action frames")
        text = PolicyLink(system, link).dbc_text()
        return Codec(Path(f"<{system_name} link>"),
                     db=cantools.database.load_string(text, database_format="dbc"))
    except ValueError as exc:
        raise LinkError(str(exc)) from None
