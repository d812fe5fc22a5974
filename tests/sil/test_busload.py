"""Bits on the wire of classic CAN frames, for the bus-load figures of the SIL."""
import numpy as np
import pytest

from sim.sil.busload import BusLoad, crc15, frame_bits, stuffed_length


def bits_of(text: bytes) -> list[int]:
    return [(b >> (7 - i)) & 1 for b in text for i in range(8)]


def test_crc15_check_value():
    # the catalogued check value of CRC-15/CAN over ASCII "123456789"
    assert crc15(bits_of(b"123456789")) == 0x059E


def test_stuffing_hand_worked():
    assert stuffed_length([0] * 4) == 4
    assert stuffed_length([0] * 5) == 6       # 00000 s
    assert stuffed_length([0] * 10) == 12     # 00000 s 0000 0 s: the stuff bit starts the next run
    assert stuffed_length([0] * 5 + [1] * 4) == 11  # 00000 s(1) 1111 -> five ones -> s


def test_frame_lengths_lie_between_the_unstuffed_and_the_worst_case():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        n = int(rng.integers(0, 9))
        bits = frame_bits(int(rng.integers(0, 2048)), bytes(rng.integers(0, 256, n, dtype=np.uint8)))
        assert 47 + 8 * n <= bits <= 47 + 8 * n + (34 + 8 * n - 1) // 4


def test_load_per_bus():
    load = BusLoad(bitrate=1e6)
    for _ in range(500):  # 500 frames of 8 zero bytes in 0.1 s
        load.add("leg0", 0, bytes(8))
    assert load.load(0.1) == {"leg0": pytest.approx(500 * 127 / 1e5)}
    with pytest.raises(ValueError, match="not a classic base frame"):
        load.add("leg0", 0x800, b"")
