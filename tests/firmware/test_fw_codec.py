"""The link's codec: the generated C (firmware/link_cartpole) against cantools frame by frame, the Python
side's quantisation and CRC, the one-line errors, and the generated files being up to date."""
from __future__ import annotations

import ctypes

import can
import numpy as np
import pytest

from firmware.codec import (STATE_SCALE, Codec, LinkError, crc8, quantize_raw, quantize_state)
from firmware.gen_codec import GEN_DIR, generate

CODEC = Codec()


def c_type(signal):
    if signal.is_float:
        return ctypes.c_float
    width = next(w for w in (8, 16, 32, 64) if signal.length <= w)
    return getattr(ctypes, f"c_{'' if signal.is_signed else 'u'}int{width}")


def c_struct(message):
    """The generated C struct of a message: one field per signal, in DBC order (cantools' layout)."""
    return type(message.name, (ctypes.Structure,),
                {"_fields_": [(s.name.lower(), c_type(s)) for s in message.signals]})


def random_raw(signal, rng):
    if signal.is_float:
        return float(np.float32(rng.uniform(-4, 4)))
    lo = -(1 << (signal.length - 1)) if signal.is_signed else 0
    hi = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    return int(rng.integers(lo, hi, endpoint=True))


@pytest.mark.parametrize("name", [m.name for m in CODEC.db.messages])
def test_c_pack_unpack_match_cantools(shim_lib, name):
    """For 200 random raw signal values per message: the C pack gives cantools' bytes, and the C
    unpack of cantools' bytes gives the raw values back."""
    message = CODEC.msg[name]
    struct = c_struct(message)
    prefix = f"tpcan_{name.lower()}"
    pack, unpack = getattr(shim_lib, prefix + "_pack"), getattr(shim_lib, prefix + "_unpack")
    rng = np.random.default_rng(0)
    for _ in range(200):
        raw = {s.name: random_raw(s, rng) for s in message.signals}
        want = message.encode(raw, scaling=False, strict=False)
        src = struct(**{k.lower(): v for k, v in raw.items()})
        buf = (ctypes.c_uint8 * 8)()
        assert pack(buf, ctypes.byref(src), ctypes.c_size_t(8)) == message.length
        assert bytes(buf)[:message.length] == want
        dst = struct()
        inbuf = (ctypes.c_uint8 * 8).from_buffer_copy(want.ljust(8, b"\0"))
        assert unpack(ctypes.byref(dst), inbuf, ctypes.c_size_t(message.length)) == 0
        got = {s.name: getattr(dst, s.name.lower()) for s in message.signals}
        assert got == pytest.approx(raw, rel=0, abs=0)


@pytest.mark.parametrize("message_name,signal_name", [
    ("SIM_STATE_POS", "X"), ("SIM_STATE_POS", "THETA"),
    ("SIM_STATE_VEL", "X_DOT"), ("SIM_STATE_VEL", "THETA_DOT")])
def test_c_decode_equals_python_decode_bit_for_bit(shim_lib, message_name, signal_name):
    """The firmware's float decode of every raw state value equals cantools' decode as float32
    exactly (scale 2^-16 keeps raw * scale within float32's 24 bits), and the C range check
    agrees with the DBC's [min, max]."""
    message = CODEC.msg[message_name]
    signal = message.get_signal_by_name(signal_name)
    prefix = f"tpcan_{message_name.lower()}_{signal_name.lower()}"
    decode = getattr(shim_lib, prefix + "_decode")
    decode.restype, decode.argtypes = ctypes.c_float, [ctypes.c_int32]
    in_range = getattr(shim_lib, prefix + "_is_in_range")
    in_range.restype, in_range.argtypes = ctypes.c_bool, [ctypes.c_int32]
    rng = np.random.default_rng(1)
    raws = rng.integers(-(1 << 23), 1 << 23, 2000)
    edges = [int(round(signal.minimum / STATE_SCALE)) + d for d in (-1, 0, 1)] + \
            [int(round(signal.maximum / STATE_SCALE)) + d for d in (-1, 0, 1)]
    for raw in list(raws) + edges + [0, 1, -1, (1 << 23) - 1]:
        raw = int(raw)
        data = message.encode({s.name: (raw if s.name == signal_name else 0)
                               for s in message.signals}, scaling=False, strict=False)
        py = np.float32(message.decode(data)[signal_name])
        c = np.float32(decode(raw))
        assert c.tobytes() == py.tobytes(), (raw, c, py)
        assert in_range(raw) == (signal.minimum <= raw * STATE_SCALE <= signal.maximum)


def test_quantize_matches_cantools_scaled_encode():
    """The simulator's quantisation (numpy) gives the raw values cantools' own scaled encode gives
    (round half to even), and quantize_state is cantools' decode of them in float32."""
    rng = np.random.default_rng(2)
    pos = CODEC.msg["SIM_STATE_POS"]
    states = np.concatenate([rng.uniform(-4, 4, (500, 2)),
                             (rng.integers(-5000, 5000, (50, 2)) + 0.5) * STATE_SCALE])
    for x, theta in states:
        data = pos.encode({"X": x, "THETA": theta, "SEQ8": 0, "CRC": 0})
        raw = pos.decode(data, scaling=False)
        assert [raw["X"], raw["THETA"]] == list(quantize_raw(np.array([x, theta])))
        decoded = pos.decode(data)
        q = quantize_state(np.array([x, theta]))
        assert q.dtype == np.float32
        assert list(q) == [np.float32(decoded["X"]), np.float32(decoded["THETA"])]


def test_quantization_error_is_below_half_resolution():
    """|decoded - sent| <= 2^-17 for in-range states: far below SPEC's observation noise (1e-3)."""
    rng = np.random.default_rng(3)
    s = rng.uniform([-3, -np.pi, -10, -50], [3, np.pi, 10, 50], (10000, 4))
    assert np.abs(quantize_state(s) - s).max() <= STATE_SCALE / 2


def test_frames_carry_crc_and_seq8():
    """State frames carry the step's low SEQ byte and a CRC-8 over id and payload."""
    frames = CODEC.state_frames(0x1234, np.array([1.0, -0.5, 0.25, 2.0]))
    for f in frames:
        assert f.data[6] == 0x34
        assert f.data[7] == crc8(f.arbitration_id, bytes(f.data[:7]))
        assert not f.is_extended_id and f.dlc == 8


@pytest.mark.parametrize("mutate,needle", [
    (lambda m: can.Message(arbitration_id=0x180, data=bytes(m.data[:7]), is_extended_id=False),
     "length 7, expected 8"),
    (lambda m: can.Message(arbitration_id=0x180, data=bytes(m.data[:6]) + b"\x55" + bytes(m.data[7:]),
                           is_extended_id=False), "CRC"),
    (lambda m: can.Message(arbitration_id=0x333, data=bytes(m.data), is_extended_id=False),
     "unknown id"),
    (lambda m: can.Message(arbitration_id=0x180, data=bytes(m.data), is_extended_id=True),
     "not a classic 11-bit"),
])
def test_decode_errors_are_one_line(mutate, needle):
    """Corrupt, short, unknown or extended frames raise LinkError with one line naming the frame."""
    good = CODEC.frame("FW_ACTION", {"SEQ": 5, "FORCE": 1.5, "FAULTS": 0})
    assert CODEC.decode(good).signals["FORCE"] == 1.5
    with pytest.raises(LinkError) as err:
        CODEC.decode(mutate(good))
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_generated_codec_is_up_to_date(tmp_path):
    """firmware/link_cartpole is exactly what cantools generates from the DBC now (regenerate with
    python -m firmware.gen_codec)."""
    for path in generate(tmp_path):
        assert path.read_text() == (GEN_DIR / path.name).read_text(), \
            f"{path.name} is stale: run python -m firmware.gen_codec"


def test_quantize_vector_path_equals_array_path():
    """quantize_state of one state vector (the SIL loop's fast path) equals the batched path,
    NaN, infinities, saturation and half-way values included."""
    rng = np.random.default_rng(4)
    rows = np.concatenate([rng.uniform(-200, 200, (300, 4)),
                           (rng.integers(-9000, 9000, (100, 4)) + 0.5) * STATE_SCALE,
                           [[np.nan, np.inf, -np.inf, 1e9]]])
    batched = quantize_state(rows)
    for row, want in zip(rows, batched):
        np.testing.assert_array_equal(quantize_state(row), want)


@pytest.mark.parametrize("name", [m.name for m in CODEC.db.messages])
def test_python_layout_matches_cantools(name):
    """The codec's own packer (the SIL's hot path) gives cantools' bytes for 300 random raw
    values per message, and its unpacker cantools' physical values, bit for bit."""
    message = CODEC.msg[name]
    layout = CODEC.layout[name]
    rng = np.random.default_rng(3)
    for _ in range(300):
        raw = {s.name: random_raw(s, rng) for s in message.signals}
        data = message.encode(raw, scaling=False, strict=False)
        assert layout.encode(raw) == data
        want = message.decode(data, decode_choices=False)
        got = layout.decode(data)
        assert got.keys() == want.keys()
        for k in want:
            assert type(got[k]) is type(want[k]) and np.array_equal(got[k], want[k]), (k, got, want)
    random_bytes = bytes(rng.integers(0, 256, message.length, dtype=np.uint8))
    assert layout.decode(random_bytes) == pytest.approx(
        message.decode(random_bytes, decode_choices=False), rel=0, abs=0, nan_ok=True)
