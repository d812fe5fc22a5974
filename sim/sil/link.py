"""The simulator's CAN link to the firmware: python-can, exactly as with a USB-CAN adapter.

In this sandbox the firmware's host port listens on TCP and speaks slcan, and python-can's
``slcan`` interface reaches it through pyserial's ``socket://`` URL: the same python-can code
path as ``slcan`` on ``/dev/ttyACM0``. Where SocketCAN exists the bus is ``socketcan`` on
``can0`` / ``vcan0``. For a real board, give the bus arguments and no firmware binary:

    python -m sim.sil RUN --no-spawn --interface slcan --channel /dev/ttyACM0@115200 --bitrate 500000
    python -m sim.sil RUN --no-spawn --interface socketcan --channel can0
"""
from __future__ import annotations

import socket
import subprocess
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import can

from firmware.codec import Codec, Decoded, LinkError


class SilTimeout(RuntimeError):
    """The controller under test did not answer within the wall-clock limit."""


@dataclass
class BusSpec:
    interface: str = "slcan"
    """python-can interface: slcan (TCP loopback or a USB adapter) or socketcan"""
    channel: str | None = None
    """None with a spawned firmware: socket://127.0.0.1:<its port> (slcan) or vcan0 (socketcan)"""
    bitrate: int | None = None
    """only for a real adapter; the loopback link has no bit timing"""


@dataclass
class LinkStats:
    sent: Counter = field(default_factory=Counter)
    received: Counter = field(default_factory=Counter)
    rejected: Counter = field(default_factory=Counter)
    """frames the simulator could not decode, by reason"""


class FirmwareProcess:
    """The host firmware, started on a free loopback port (or on a SocketCAN interface)."""

    def __init__(self, binary: Path, *, timeout_ms: int, socketcan: str | None = None):
        binary = Path(binary)
        if not binary.is_file():
            raise FileNotFoundError(f"{binary}: no firmware binary; build it with make firmware")
        args = [str(binary), "--timeout-ms", str(timeout_ms), "--once"]
        args += ["--socketcan", socketcan] if socketcan else ["--listen", "127.0.0.1:0"]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        self.banner = self.proc.stdout.readline().strip()
        if not self.banner.startswith("firmware:"):
            err = self.proc.stderr.read().strip() if self.proc.poll() is not None else ""
            raise RuntimeError(f"{binary} did not start: {err or self.banner!r}")
        self.port = int(self.banner.split("127.0.0.1:")[1].split()[0]) if not socketcan else None

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for stream in (self.proc.stdout, self.proc.stderr):
            stream.close()


class Link:
    """Send and receive decoded frames over a python-can bus, logging every frame."""

    def __init__(self, bus: can.BusABC, *, log_path: Path | None = None,
                 answer_timeout_s: float = 1.0):
        self.bus, self.codec = bus, Codec()
        self.answer_timeout_s = answer_timeout_s
        self.stats = LinkStats()
        self.logger = can.Logger(str(log_path)) if log_path else None
        self.last_status: dict | None = None

    @classmethod
    def open(cls, spec: BusSpec, firmware: FirmwareProcess | None, **kwargs) -> "Link":
        channel = spec.channel
        if channel is None and firmware is not None:
            channel = f"socket://127.0.0.1:{firmware.port}" if spec.interface == "slcan" else "vcan0"
        if channel is None:
            raise ValueError("no CAN channel: give --channel or a firmware binary to start")
        options = {"sleep_after_open": 0} if spec.interface == "slcan" else {}
        if spec.bitrate:
            options["bitrate"] = spec.bitrate
        bus = can.Bus(interface=spec.interface, channel=channel, **options)
        port = getattr(getattr(bus, "serialPortOrig", None), "_socket", None)
        if isinstance(port, socket.socket):
            # pyserial's socket:// leaves Nagle on; three small frames per step would then wait
            # for delayed ACKs. A serial adapter has no such buffering.
            port.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return cls(bus, **kwargs)

    def send(self, msg: can.Message) -> None:
        msg.timestamp = time.time()
        self.bus.send(msg)
        self.stats.sent[self.codec.by_id[msg.arbitration_id].name
                        if msg.arbitration_id in self.codec.by_id else "other"] += 1
        if self.logger:
            msg.is_rx = False
            self.logger.on_message_received(msg)

    def receive(self, timeout_s: float) -> Decoded | None:
        """One decoded frame, or None when nothing usable arrived within ``timeout_s``."""
        msg = self.bus.recv(timeout_s)
        return None if msg is None else self._decode(msg)

    def _decode(self, msg: can.Message) -> Decoded | None:
        if self.logger:
            self.logger.on_message_received(msg)
        try:
            frame = self.codec.decode(msg)
        except LinkError as exc:
            self.stats.rejected[str(exc).split(": ", 1)[-1].split(" (")[0]] += 1
            return None
        self.stats.received[frame.name] += 1
        if frame.name == "FW_STATUS":
            self.last_status = frame.signals
        return frame

    def wait_for(self, name: str, seq: int | None = None, timeout_s: float | None = None,
                 what: str = "") -> Decoded:
        """The next frame ``name`` (with SEQ ``seq``); SilTimeout after the wall-clock limit."""
        limit = self.answer_timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise SilTimeout(f"no {name}{'' if seq is None else f' for SEQ {seq}'} within "
                                 f"{limit:.3g} s{what}")
            frame = self.receive(left)
            if frame is not None and frame.name == name and (
                    seq is None or frame.signals["SEQ"] == seq):
                return frame

    def drain(self, quiet_s: float = 0.02) -> list[Decoded]:
        """Everything that arrives until the bus is quiet for ``quiet_s``."""
        frames = []
        while (msg := self.bus.recv(quiet_s)) is not None:
            if (frame := self._decode(msg)) is not None:
                frames.append(frame)
        return frames

    def close(self) -> None:
        if self.logger:
            self.logger.stop()
        self.bus.shutdown()
