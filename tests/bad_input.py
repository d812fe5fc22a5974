"""Shared pieces of the bad-input matrices: files damaged in the ways the matrices name, and the
assertion every case makes (exit status 2, one stderr line naming the problem, nothing left)."""
from __future__ import annotations

import os
import zipfile
from pathlib import Path


class Hostile:
    """Unpickling this runs ``touch <marker>``: a loader that runs it has been taken over."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def flip_byte_in_member(path: Path, member_suffix: str = "data/0") -> None:
    """Flip one byte inside a zip member's stored data (the first whose name ends with
    ``member_suffix``), leaving the zip's structure intact: only its CRC can tell."""
    with zipfile.ZipFile(path) as zf:
        info = next(i for i in zf.infolist() if i.filename.endswith(member_suffix))
    raw = bytearray(path.read_bytes())
    name_len, extra_len = (int.from_bytes(raw[info.header_offset + k:info.header_offset + k + 2],
                                          "little") for k in (26, 28))
    start = info.header_offset + 30 + name_len + extra_len
    raw[start + info.compress_size // 2] ^= 0x40
    path.write_bytes(bytes(raw))


def truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def assert_refused(rc: int, err: str, words: str, prog: str, left_behind: list[Path]) -> None:
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"{prog}: error:") and words in lines[0], lines
    assert not [p for p in left_behind if p.exists()], left_behind
