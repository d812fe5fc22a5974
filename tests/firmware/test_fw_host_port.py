"""The host port's transmission never blocks (issue 10): a client that stops reading for 3 s
while it keeps sending steps fills the firmware's bounded queue; the firmware drops whole frames
and counts them, and its wall-clock watchdog (real-time mode, 50 ms) still fires during the
stall, not when the client reads again.

"During the stall" is causal, not a speed: the firmware reports the expiry on stderr, and the
report must arrive while the client is still not reading. A firmware blocked in write() could
only report it after the client reads again."""
from __future__ import annotations

import re
import select
import socket
import subprocess
import time

import can
import pytest

from firmware.codec import Codec, Command, Fault
from sim.sil.link import slcan_line
from tests.firmware.conftest import STUB_POLICY, make

STALL_S = 3.0
TIMEOUT_MS = 50
EXPIRED = re.compile(r"watchdog expired at \d+ us \(real time\), (\d+) us after the last valid")
LEFT = re.compile(r"client left; steps (\d+), timeouts (\d+), rx overflow \d+, tx dropped (\d+)")


@pytest.fixture(scope="module")
def host_firmware(fw_build):
    make("firmware", POLICY_DIR=str(STUB_POLICY), FW_BUILD=str(fw_build / "host_port"))
    return fw_build / "host_port/stub_policy/host/firmware"


def test_tx_never_blocks_and_watchdog_fires_on_time(host_firmware):
    """Stop reading for 3 s while flooding steps without state: the watchdog report (>= 50 ms
    after the last valid state) arrives during the stall, frames are dropped and counted, what
    was queued arrives afterwards as whole, intact frames, and the next step shows TIMEOUT
    latched."""
    codec = Codec()
    proc = subprocess.Popen([str(host_firmware), "--listen", "127.0.0.1:0", "--timeout-ms",
                             str(TIMEOUT_MS), "--once", "--verbose"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        port = int(re.search(r"127\.0\.0\.1:(\d+)", proc.stdout.readline()).group(1))
        client = socket.socket()
        client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # fill up quickly
        client.connect(("127.0.0.1", port))
        client.sendall(slcan_line(codec.command_frame(Command.ENABLE))
                       + b"".join(slcan_line(m) for m in codec.state_frames(1, [0.1, 0, 0, 0]))
                       + slcan_line(codec.step_frame(1, 0)))
        client.setblocking(False)
        stderr_lines, seq, pending, start = [], 2, b"", time.monotonic()
        while time.monotonic() - start < STALL_S:  # never read the socket in here
            if not pending:
                pending = b"".join(slcan_line(codec.step_frame(s & 0xFFFF, 0))
                                   for s in range(seq, seq + 50))
                seq += 50
            try:
                pending = pending[client.send(pending):]  # a line may go out in two parts
            except BlockingIOError:
                pass
            if select.select([proc.stderr], [], [], 0.001)[0]:
                stderr_lines.append(proc.stderr.readline())
        during = "".join(stderr_lines)
        client.setblocking(True)
        client.settimeout(2.0)  # quiet time that ends the drain; generous for a loaded machine
        client.sendall(pending)
        data = b""
        try:
            while chunk := client.recv(65536):
                data += chunk
        except TimeoutError:
            pass
        # what was queued before the queue filled is old; a new step shows the latched fault
        client.sendall(slcan_line(codec.step_frame(seq & 0xFFFF, 0)))
        after, wanted = b"", f"t180{8}{seq & 0xFF:02X}{(seq >> 8) & 0xFF:02X}".encode()
        client.settimeout(10.0)
        try:  # anything still queued may come first: read until this step's FW_ACTION
            while wanted not in after and (chunk := client.recv(65536)):
                after += chunk
        except TimeoutError:
            pass
        client.close()
        rest = proc.stderr.read()
    finally:
        proc.kill()
        proc.wait()
    late = EXPIRED.search(during)
    assert late, f"no watchdog report while the client was not reading: {during!r} / {rest!r}"
    assert int(late.group(1)) > TIMEOUT_MS * 1000
    left = LEFT.search(rest)
    assert left and int(left.group(2)) == 1 and int(left.group(3)) > 0, rest
    lines = data.split(b"\r")[:-1]
    frames = [codec.decode(can.Message(arbitration_id=int(line[1:4], 16),
                                       data=bytes.fromhex(line[5:].decode()),
                                       is_extended_id=False)) for line in lines]
    assert all(line[:1] == b"t" and len(line) == 5 + 2 * int(line[4:5]) for line in lines)
    assert [f for f in frames if f.name == "FW_ACTION"], "nothing of the queue arrived"
    line = next((x for x in after.split(b"\r") if x.startswith(wanted)), None)
    assert line, f"no FW_ACTION for step {seq} after the stall: {after!r}"
    last = codec.decode(can.Message(arbitration_id=0x180, data=bytes.fromhex(line[5:].decode()),
                                    is_extended_id=False)).signals
    assert last["SEQ"] == seq & 0xFFFF and last["FAULTS"] & Fault.TIMEOUT and last["FORCE"] == 0.0


def test_an_idle_first_client_starves_nobody(host_firmware):
    """Issue 20 item 8: while an idle client holds the firmware, each later one is closed at
    once (it reads EOF) instead of waiting in the listen backlog; the idle client's link still
    works, and once it leaves the next client is served."""
    proc = subprocess.Popen([str(host_firmware), "--listen", "127.0.0.1:0", "--verbose"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        port = int(re.search(r"127\.0\.0\.1:(\d+)", proc.stdout.readline()).group(1))
        idle = socket.create_connection(("127.0.0.1", port), timeout=30)
        for _ in range(50):
            later = socket.create_connection(("127.0.0.1", port), timeout=30)
            assert later.recv(64) == b"", "a later client was answered while one is served"
            later.close()
        idle.sendall(b"V\r")
        assert idle.recv(64) == b"V1013\r"
        idle.close()
        while "client left" not in (line := proc.stderr.readline()):  # the firmware saw it go
            assert line, "the firmware exited"
        assert re.search(r"refused 50\b", line), line
        served = socket.create_connection(("127.0.0.1", port), timeout=30)
        served.sendall(b"V\r")
        assert served.recv(64) == b"V1013\r"
        served.close()
    finally:
        proc.kill()
        proc.wait()
