"""The link's two departures from plain ``can.Bus(interface="slcan")``, checked against
python-can itself over pyserial's ``loop://`` port: a step's frames in one write are exactly the
lines python-can's ``send`` writes, and the line-wise reader yields the messages python-can's
byte-wise reader does."""
from __future__ import annotations

import can
import numpy as np
from can.interfaces.slcan import slcanBus

from firmware.codec import Codec, Command
from sim.sil.link import SlcanLineBus as _SlcanLineBus, slcan_line

CODEC = Codec()
FRAMES = (CODEC.state_frames(7, np.array([0.1, -0.2, 0.3, -4.5])) + [CODEC.step_frame(7, 123456, True),
          CODEC.command_frame(Command.ENABLE),
          can.Message(arbitration_id=0x1ABCDEF, data=b"\1\2", is_extended_id=True),
          can.Message(arbitration_id=0x123, data=b"", is_extended_id=False)])


def written_by_python_can(msg: can.Message) -> bytes:
    bus = slcanBus("loop://", sleep_after_open=0)
    try:
        bus.serialPortOrig.read(bus.serialPortOrig.in_waiting)  # the "O\r" of open
        bus.send(msg)
        return bus.serialPortOrig.read(bus.serialPortOrig.in_waiting)
    finally:
        bus.shutdown()


def test_one_write_is_python_cans_lines():
    """slcan_line(msg) is byte for byte what slcanBus.send writes, for every kind of frame the
    harness sends."""
    for msg in FRAMES:
        assert slcan_line(msg) == written_by_python_can(msg)


def received(bus_class) -> list[can.Message]:
    bus = bus_class("loop://", sleep_after_open=0)
    try:
        bus.serialPortOrig.write(b"".join(slcan_line(m) for m in FRAMES) + b"\a\r")
        out = []
        while (msg := bus.recv(0.05)) is not None:
            out.append(msg)
        return out
    finally:
        bus.shutdown()


def test_line_reader_yields_python_cans_messages():
    """Fed the same bytes (frames, an error bell, the open command's echo), the line-wise reader
    and python-can's byte-wise one give equal messages."""
    ours, theirs = received(_SlcanLineBus), received(slcanBus)
    assert len(ours) == len(FRAMES) == len(theirs)
    for a, b in zip(ours, theirs):
        assert a.equals(b, timestamp_delta=None)
