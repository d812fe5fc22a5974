"""The MIT actuator protocol: layout (DBC through cantools), quantisation (Python and the C
header, bit for bit, with every compiler of the project at -Werror), special frames."""
from __future__ import annotations

import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from firmware.protocols import mit_actuator as mit
from tests.firmware.conftest import ROOT

HEADER_DIR = ROOT / "firmware/protocols"
SHIM = ROOT / "tests/firmware/c/mit_shim.c"
WARN = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wconversion"]


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    out = tmp_path_factory.mktemp("mit") / "libmit.so"
    subprocess.run(["cc", "-O2", "-shared", "-fPIC", *WARN, "-I", str(HEADER_DIR), str(SHIM),
                    "-o", str(out), "-lm"], check=True)
    return ctypes.CDLL(str(out))


def test_zero_command_packs_to_the_worked_bytes():
    # p 0 -> (0 + 12.5) * 65535 / 25 = 32767.5 -> 32767 = 0x7FFF; v 0 -> 65 * 4095 / 130 = 2047.5
    # -> 0x7FF; kp 0, kd 0 -> 0; t 0 -> 0x7FF: 7F FF | 7F F|0 00 | 00 0|7 FF
    data = mit.pack_command(mit.MotorCommand(0.0, 0.0, 0.0, 0.0, 0.0))
    assert data.hex() == "7fff7ff0000007ff"


def test_range_ends_and_out_of_range_values_clamp():
    top = mit.pack_command(mit.MotorCommand(12.5, 65.0, 500.0, 5.0, 18.0))
    assert top.hex() == "ffffffffffffffff"  # every field at 2^bits - 1: the wire cannot tell
    # it from a special frame prefix, but its last byte 0xFF is no special frame
    assert top not in mit.SPECIAL
    assert mit.pack_command(mit.MotorCommand(99, 1e9, 1e9, 99, 1e9)) == top
    low = mit.pack_command(mit.MotorCommand(-99, -1e9, -5, -1, float("-inf")))
    assert low.hex() == "0000000000000000"
    assert mit.pack_command(mit.MotorCommand(*[float("nan")] * 5)) == low


def test_cantools_scaled_decoding_agrees_with_the_protocol_mapping():
    rng = np.random.default_rng(1)
    msg = mit.database().get_message_by_frame_id(2)
    for _ in range(500):
        cmd = mit.MotorCommand(*rng.uniform([-12.5, -65, 0, 0, -18], [12.5, 65, 500, 5, 18]))
        data = mit.pack_command(cmd)
        scaled = msg.decode(data)
        exact = mit.unpack_command(data)
        for name, value in zip(("P_DES", "V_DES", "KP", "KD", "T_FF"), vars(exact).values()):
            assert scaled[name] == pytest.approx(value, rel=1e-6, abs=1e-5), name  # float32


def test_c_and_python_agree_bit_for_bit(lib):
    rng = np.random.default_rng(0)
    lo = np.array([-12.5, -65, 0, 0, -18])
    hi = np.array([12.5, 65, 500, 5, 18])
    values = rng.uniform(lo * 1.2, hi * 1.2, (5000, 5)).astype(np.float32)
    values[:5] = [lo, hi, (lo + hi) / 2, [np.nan] * 5, [np.inf, -np.inf, np.inf, -np.inf, 0]]
    c_out, c_back = (ctypes.c_uint8 * 8)(), (ctypes.c_float * 5)()
    for row in values:
        py = mit.pack_command(mit.MotorCommand(*map(float, row)))
        lib.shim_pack_command((ctypes.c_float * 5)(*row), c_out)
        assert bytes(c_out) == py, row
        lib.shim_unpack_command(c_out, c_back)
        back = np.array(list(vars(mit.unpack_command(py)).values()), np.float32)
        assert np.array_equal(np.array(c_back, np.float32).view(np.uint32), back.view(np.uint32))
    r_out, r_back = (ctypes.c_uint8 * 6)(), (ctypes.c_float * 4)()
    for row in values[:1000]:
        rep = mit.MotorReply(2, float(row[0]), float(row[1]), float(row[4]))
        lib.shim_pack_reply(ctypes.c_uint8(2), (ctypes.c_float * 3)(row[0], row[1], row[4]), r_out)
        assert bytes(r_out) == mit.pack_reply(rep)
        assert lib.shim_unpack_reply(r_out, ctypes.c_uint8(6), r_back) == 0
        py = mit.unpack_reply(bytes(r_out))
        assert list(np.float32(r_back[1:])) == [np.float32(v) for v in (py.position, py.velocity, py.torque)]


def test_special_frames_and_bad_frames_are_recognised(lib):
    kinds = {mit.ENTER_MOTOR_MODE: 0xFC, mit.EXIT_MOTOR_MODE: 0xFD, mit.ZERO_POSITION: 0xFE}
    for data, kind in kinds.items():
        assert lib.shim_frame_kind((ctypes.c_uint8 * 8)(*data), ctypes.c_uint8(8)) == kind
        with pytest.raises(mit.ProtocolError, match="special frame"):
            mit.unpack_command(data)
    ordinary = mit.pack_command(mit.MotorCommand(0.1, 0, 20, 0.5, 0))
    assert lib.shim_frame_kind((ctypes.c_uint8 * 8)(*ordinary), ctypes.c_uint8(8)) == 0
    assert lib.shim_frame_kind((ctypes.c_uint8 * 8)(*ordinary), ctypes.c_uint8(7)) == -1
    bad_id = bytes([7]) + mit.pack_reply(mit.MotorReply(1, 0, 0, 0))[1:]
    assert lib.shim_unpack_reply((ctypes.c_uint8 * 6)(*bad_id), ctypes.c_uint8(6),
                                 (ctypes.c_float * 4)()) == -1
    with pytest.raises(mit.ProtocolError, match="motor id 7"):
        mit.unpack_reply(bad_id)
    with pytest.raises(mit.ProtocolError, match="5 bytes"):
        mit.unpack_reply(bad_id[:5])


@pytest.mark.parametrize("compiler", ["gcc", "clang", "arm-none-eabi-gcc"])
def test_header_is_warning_free_on_every_compiler(compiler, tmp_path):
    if shutil.which(compiler) is None:
        pytest.fail(f"{compiler} is not installed (.ci/apt-packages.txt lists it)")
    extra = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"] \
        if compiler.startswith("arm") else []
    subprocess.run([compiler, "-O2", "-c", *WARN, *extra, "-I", str(HEADER_DIR), str(SHIM),
                    "-o", str(tmp_path / "shim.o")], check=True)
