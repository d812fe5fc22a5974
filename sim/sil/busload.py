"""Bus load of classic CAN from the frames actually sent: each frame's exact length on the wire
(bit stuffing of its own bits included), summed per bus over simulated time.

python-can and cantools count frames, not bits on the wire, so the frame's bits are laid out
here (ISO 11898-1, base format): SOF, 11-bit id, RTR, IDE, r0, DLC, data, CRC-15 are stuffed
(a complement bit after five equal bits); CRC delimiter, ACK slot and delimiter, 7-bit EOF and
the 3-bit intermission are not.
"""
from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

CRC15_POLY = 0x4599
UNSTUFFED_TAIL_BITS = 1 + 2 + 7 + 3
"""CRC delimiter, ACK slot + delimiter, end of frame, intermission"""


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= CRC15_POLY
    return crc


def stuffed_length(bits: list[int]) -> int:
    """Length after stuffing: a stuff bit after every run of five equal bits (it starts the next run)."""
    out, run, last = 0, 0, None
    for b in bits:
        out += 1
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            out += 1  # the stuff bit, of the opposite level
            last, run = 1 - b, 1
    return out


def frame_bits(arbitration_id: int, data: bytes) -> int:
    """Bits on the wire of one base-format data frame, stuffing and intermission included.

    >>> frame_bits(0x000, bytes(8))  # 111 bits unstuffed, plus 16 stuff bits
    127
    """
    if not 0 <= arbitration_id < 1 << 11 or len(data) > 8:
        raise ValueError(f"not a classic base frame: id {arbitration_id:#x}, {len(data)} bytes")
    head = [0, *_bits(arbitration_id, 11), 0, 0, 0, *_bits(len(data), 4)]
    for byte in data:
        head += _bits(byte, 8)
    stuffed = stuffed_length(head + _bits(crc15(head), 15))
    return stuffed + UNSTUFFED_TAIL_BITS


@dataclass
class BusLoad:
    """Bits sent per bus; ``load`` divides by what the bit rate carries in the elapsed time."""

    bitrate: float = 1_000_000.0
    bits: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    frames: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    def add(self, bus: str, arbitration_id: int, data: bytes) -> None:
        self.bits[bus] += frame_bits(arbitration_id, data)
        self.frames[bus] += 1

    def load(self, seconds: float) -> dict[str, float]:
        """Fraction of the bus's capacity used over ``seconds`` of (simulated) time, per bus."""
        if seconds <= 0:
            raise ValueError("bus load needs a positive duration")
        return {bus: n / (self.bitrate * seconds) for bus, n in sorted(self.bits.items())}
