"""The simulator's CAN link to the firmware: python-can, exactly as with a USB-CAN adapter.

In this sandbox the firmware's host port listens on TCP and speaks slcan, and python-can's
``slcan`` interface reaches it through pyserial's ``socket://`` URL: the same python-can code
path as ``slcan`` on ``/dev/ttyACM0``. Where SocketCAN exists the bus is ``socketcan`` on
``can0`` / ``vcan0``. For a real board, give the bus arguments and no firmware binary:

    python -m sim.sil RUN --no-spawn --interface slcan --channel /dev/ttyACM0@115200 --bitrate 500000
    python -m sim.sil RUN --no-spawn --interface socketcan --channel can0
"""
from __future__ import annotations

import select
import socket
import subprocess
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import can
import serial

from can.interfaces.slcan import slcanBus as _SlcanBus

from firmware.codec import Codec, Decoded, LinkError


class SilError(RuntimeError):
    """A SIL run cannot go on; the message is one line naming what and where."""


class SilTimeout(SilError):
    """The controller under test did not answer within the wall-clock limit."""


class LinkDown(SilError):
    """The CAN link failed: the bus could not be opened, or the peer went away."""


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
    """The host firmware, started on a free loopback port (or on a SocketCAN interface), in
    lockstep (its watchdog counts SIM_STEP's simulated time) or in real time. Its stderr
    (--verbose: watchdog expiries, frame counters) goes to a file, read by ``stderr_text``."""

    def __init__(self, binary: Path, *, timeout_ms: int, socketcan: str | None = None,
                 lockstep: bool = True):
        binary = Path(binary)
        if not binary.is_file():
            raise SilError(f"{binary}: no firmware binary; build it with make firmware RUN=...")
        args = [str(binary), "--timeout-ms", str(timeout_ms), "--once", "--verbose"]
        args += ["--lockstep"] if lockstep else []
        args += ["--socketcan", socketcan] if socketcan else ["--listen", "127.0.0.1:0"]
        self.binary, self.lockstep = binary, lockstep
        self.stderr = tempfile.TemporaryFile("w+")
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=self.stderr, text=True)
        self.banner = self.proc.stdout.readline().strip()
        if not self.banner.startswith("firmware:"):
            self.proc.wait(5) if self.proc.poll() is None else None
            err = self.stderr_text().strip().splitlines()
            self.close()
            raise SilError(f"{binary} did not start: {err[-1] if err else self.banner!r}")
        self.port = int(self.banner.split("127.0.0.1:")[1].split()[0]) if not socketcan else None

    @property
    def pid(self) -> int:
        return self.proc.pid

    def stderr_text(self) -> str:
        self.stderr.flush()
        self.stderr.seek(0)
        return self.stderr.read()

    def exit_note(self, wait_s: float = 0.0) -> str:
        """'' while it runs, else how it ended (for an error message). ``wait_s``: how long to
        give a process that may be dying (its socket can close before the kernel reaps it)."""
        try:
            rc = self.proc.wait(wait_s) if wait_s > 0 else self.proc.poll()
        except subprocess.TimeoutExpired:
            rc = None
        if rc is None:
            return ""
        how = f"killed by signal {-rc}" if rc < 0 else f"exited with status {rc}"
        return f"the firmware (pid {self.proc.pid}) {how}"

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc.stdout.close()
        self.stderr.close()


class Link:
    """Send and receive decoded frames over a python-can bus, logging every frame."""

    def __init__(self, bus: can.BusABC, *, log_path: Path | None = None,
                 answer_timeout_s: float = 1.0, codec: Codec | None = None):
        self.bus, self.codec = bus, Codec() if codec is None else codec
        """the link of the run's system (Codec.for_system); None: the cartpole's"""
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
            raise SilError("no CAN channel: give --channel or a firmware binary to start")
        options = {"sleep_after_open": 0} if spec.interface == "slcan" else {}
        if spec.bitrate:
            options["bitrate"] = spec.bitrate
        try:
            if spec.interface == "slcan":
                bus = open_slcan(channel, **options)
            else:
                bus = can.Bus(interface=spec.interface, channel=channel, **options)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise LinkDown(f"cannot open the CAN bus (interface {spec.interface}, channel "
                           f"{channel}): {_one_line(exc)}") from None
        return cls(bus, **kwargs)

    def send(self, msg: can.Message) -> None:
        self.send_many([msg])

    def send_many(self, msgs: list[can.Message]) -> None:
        """Send frames in order; over slcan in one write (the lines python-can's slcan ``send``
        writes, joined), elsewhere one ``bus.send`` each."""
        now = time.time()
        port = getattr(self.bus, "serialPortOrig", None)
        with link_errors("send"):
            if isinstance(self.bus, _SlcanBus) and port is not None and len(msgs) > 1:
                port.write(b"".join(slcan_line(m) for m in msgs))
                port.flush()
            else:
                for msg in msgs:
                    self.bus.send(msg)
        for msg in msgs:
            msg.timestamp = now
            self.stats.sent[self.codec.by_id[msg.arbitration_id].name
                            if msg.arbitration_id in self.codec.by_id else "other"] += 1
            if self.logger:
                msg.is_rx = False
                self.logger.on_message_received(msg)

    def receive(self, timeout_s: float) -> Decoded | None:
        """One decoded frame, or None when nothing usable arrived within ``timeout_s``."""
        with link_errors("receive"):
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
        """The next frame ``name`` (with SEQ ``seq``); SilTimeout after the wall-clock limit,
        naming the frame, the SEQ and ``what`` it was waited for."""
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
        while True:
            with link_errors("receive"):
                msg = self.bus.recv(quiet_s)
            if msg is None:
                return frames
            if (frame := self._decode(msg)) is not None:
                frames.append(frame)

    def close(self) -> None:
        if self.logger:
            self.logger.stop()
        try:
            self.bus.shutdown()
        except (can.CanError, OSError):
            pass  # the peer is gone already: nothing left to close politely


class SlcanLineBus(_SlcanBus):
    """python-can's slcan bus, reading whole lines per system call.

    ``slcanBus._read`` takes a line byte by byte, and over ``socket://`` pyserial spends a select
    and a recv on each byte (88 system calls for a step's two answers). This ``_read`` keeps its
    contract (the next line up to and including its '\\r' or '\\a', or None after the timeout)
    but fetches what is waiting in one recv; the parsing (``_recv_internal``) is python-can's."""

    def _take_line(self) -> str | None:
        ends = [i for i in (self._buffer.find(b"\r"), self._buffer.find(b"\a")) if i >= 0]
        if not ends:
            return None
        line = self._buffer[: min(ends) + 1].decode()
        del self._buffer[: min(ends) + 1]
        return line

    def _read(self, timeout: float | None) -> str | None:
        port = self.serialPortOrig
        sock = getattr(port, "_socket", None)
        deadline = None if timeout is None else time.monotonic() + timeout
        with can.interfaces.slcan.error_check("Could not read from serial device"):
            while (line := self._take_line()) is None:
                left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
                if isinstance(sock, socket.socket):
                    if not select.select([sock], [], [], left)[0]:
                        return None
                    data = sock.recv(65536)
                    if not data:
                        raise serial.SerialException("socket disconnected")
                else:
                    port.timeout = left
                    data = port.read(max(1, port.in_waiting))
                    if not data:
                        return None
                self._buffer.extend(data)
        return line


def open_slcan(channel: str, **options) -> SlcanLineBus:
    """python-can's slcan bus on ``channel`` (the class can.Bus picks, reading line-wise);
    over TCP without Nagle: pyserial's socket:// leaves it on, and the few small frames of a
    step would then wait for delayed ACKs. A serial adapter has no such buffering."""
    bus = SlcanLineBus(channel=channel, **options)
    port = getattr(bus.serialPortOrig, "_socket", None)
    if isinstance(port, socket.socket):
        port.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return bus


def slcan_line(msg: can.Message) -> bytes:
    """The slcan line python-can's ``slcanBus.send`` writes for a classic data frame."""
    head = f"T{msg.arbitration_id:08X}" if msg.is_extended_id else f"t{msg.arbitration_id:03X}"
    return f"{head}{msg.dlc:d}{bytes(msg.data).hex().upper()}\r".encode()


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) < 300 else text[:297] + "..."


class link_errors:
    """Turn python-can / pyserial / socket errors of a bus call into one-line LinkDown."""

    def __init__(self, what: str):
        self.what = what

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if exc is not None and isinstance(exc, (can.CanError, OSError)):
            raise LinkDown(f"CAN link lost on {self.what}: {_one_line(exc)}") from None
        return False
