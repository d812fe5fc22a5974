"""Fixtures for the firmware tests: builds go through firmware/firmware.mk (one definition of the
flags), into a per-session temporary folder; the core is driven through ctypes with a fake HAL."""
from __future__ import annotations

import ctypes
import os
import subprocess
import sys
from pathlib import Path

import can
import pytest

from firmware.codec import Codec, Command, Decoded

ROOT = Path(__file__).resolve().parents[2]
STUB_POLICY = ROOT / "firmware/fuzz/stub_policy"


def make(*targets: str, **variables: str) -> subprocess.CompletedProcess:
    """Run top-level make targets with variables; fails the test with make's output."""
    cmd = ["make", "--no-print-directory", "-s", *targets,
           f"PY={sys.executable}", *(f"{k}={v}" for k, v in variables.items())]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    if proc.returncode != 0:
        pytest.fail(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture(scope="session")
def fw_build(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fw_build")


class Counters(ctypes.Structure):
    _fields_ = [(name, ctypes.c_uint32) for name in (
        "steps", "rejected_seq", "unknown_id", "bad_frame", "missing_state", "invalid_state",
        "lost_seq", "tx_error", "timeouts")]


class CoreUnderTest:
    """The firmware core with a fake HAL: frames in with an explicit time, sent frames out."""

    def __init__(self, lib: ctypes.CDLL):
        self.lib = lib
        self.codec = Codec()
        lib.shim_sent.restype = ctypes.c_int
        lib.shim_prev_action.restype = ctypes.c_float
        lib.fw_crc8.restype = ctypes.c_uint8
        self.gain = ctypes.c_float.in_dll(lib, "stub_policy_gain")
        self.clip = ctypes.c_int.in_dll(lib, "stub_policy_clip")
        self.self_test_error = ctypes.c_float.in_dll(lib, "stub_policy_self_test_error")

    def init(self, timeout_us: int = 50_000, now_us: int = 0, self_test_error: float = 0.0,
             lockstep: bool = False) -> None:
        """Restart the core; with ``lockstep`` its clock is SIM_STEP's SIM_TIME."""
        self.gain.value, self.clip.value = 1.0, 1
        self.self_test_error.value = self_test_error
        self.lockstep = lockstep
        self.lib.shim_init(ctypes.c_uint32(timeout_us), ctypes.c_uint32(now_us),
                           ctypes.c_int(int(lockstep)))

    def send(self, msg: can.Message, now_us: int, *, flags: int = 0) -> None:
        data = bytes(msg.data)
        buf = (ctypes.c_uint8 * 8).from_buffer_copy(data.ljust(8, b"\0"))
        flags |= (1 if msg.is_extended_id else 0) | (2 if msg.is_remote_frame else 0)
        self.lib.shim_frame(ctypes.c_uint32(msg.arbitration_id), ctypes.c_uint8(flags),
                            ctypes.c_uint8(len(data)), buf, ctypes.c_uint32(now_us))

    def tick(self, now_us: int) -> None:
        self.lib.shim_tick(ctypes.c_uint32(now_us))

    def sent(self) -> list[Decoded]:
        """Frames the core sent since the last call, decoded (CRC and length checked)."""
        out = []
        for i in range(self.lib.shim_sent_count()):
            frame_id, data = ctypes.c_uint32(), (ctypes.c_uint8 * 8)()
            n = self.lib.shim_sent(ctypes.c_uint32(i), ctypes.byref(frame_id), data)
            out.append(self.codec.decode(can.Message(arbitration_id=frame_id.value,
                                                     data=bytes(data)[:n], is_extended_id=False)))
        self.lib.shim_clear_sent()
        return out

    @property
    def mode(self) -> int:
        return self.lib.shim_mode()

    @property
    def counters(self) -> Counters:
        c = Counters()
        self.lib.shim_counters(ctypes.byref(c))
        return c

    @property
    def prev_action(self) -> float:
        return self.lib.shim_prev_action()

    # -- conveniences ----------------------------------------------------------------------
    def enable(self, now_us: int = 0) -> list[Decoded]:
        self.send(self.codec.command_frame(Command.ENABLE), now_us)
        return self.sent()

    def step(self, seq: int, state, now_us: int, *, sim_time_us: int | None = None,
             lockstep: bool | None = None) -> list[Decoded]:
        """State frames (none when ``state`` is None) and SIM_STEP, all at host time ``now_us``;
        SIM_TIME is ``sim_time_us`` (default ``now_us``), LOCKSTEP the core's clock (default)."""
        if state is not None:
            for msg in self.codec.state_frames(seq, state):
                self.send(msg, now_us)
        self.send(self.codec.step_frame(seq, now_us if sim_time_us is None else sim_time_us,
                                        self.lockstep if lockstep is None else lockstep), now_us)
        return self.sent()


@pytest.fixture(scope="session")
def shim_lib(fw_build) -> ctypes.CDLL:
    make("fw-shim", POLICY_DIR=str(STUB_POLICY), FW_BUILD=str(fw_build))
    return ctypes.CDLL(str(fw_build / "stub_policy/shim/libfwshim.so"))


@pytest.fixture
def core(shim_lib) -> CoreUnderTest:
    c = CoreUnderTest(shim_lib)
    c.init()
    return c


@pytest.fixture(scope="session")
def quadruped_export(tmp_path_factory) -> tuple[Path, Path]:
    """(run, export) of an untrained seeded quadruped actor: the legged firmware's policy."""
    from export.pipeline import export
    from export.sources import load_run
    from training.untrained_run import make_actor_run

    tmp = tmp_path_factory.mktemp("quadruped")
    run = make_actor_run(tmp / "quad", "quadruped", "quadruped-aug")
    export(load_run(run), tmp / "export", cost=False)
    return run, tmp / "export"
