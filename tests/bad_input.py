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


CENTRAL_EXTERNAL_ATTRIBUTES = 38
"""offset of the external attributes in a zip central-directory entry"""
CENTRAL_COMPRESSION_METHOD = 10
"""offset of the compression method in a zip central-directory entry"""


def central_entry(path: Path, member_suffix: str = "data/0") -> int:
    """Offset of the central-directory entry of the first member whose name ends with
    ``member_suffix``."""
    raw = path.read_bytes()
    at = raw.find(b"PK\x01\x02")
    while at >= 0:
        name_len = int.from_bytes(raw[at + 28:at + 30], "little")
        if raw[at + 46:at + 46 + name_len].decode().endswith(member_suffix):
            return at
        at = raw.find(b"PK\x01\x02", at + 4)
    raise LookupError(f"{path}: no member ending in {member_suffix}")


def flip_at(path: Path, offset: int, bits: int) -> None:
    raw = bytearray(path.read_bytes())
    raw[offset] ^= bits
    path.write_bytes(bytes(raw))


def mark_member_as_folder(path: Path, member_suffix: str = "data/0") -> None:
    """Issue 20's offset-3321 attack: bit 0x10 (MS-DOS "directory") of a member's external
    attributes. The CRCs still hold; torch's reader skips the member, leaving its tensor
    uninitialised."""
    flip_at(path, central_entry(path, member_suffix) + CENTRAL_EXTERNAL_ATTRIBUTES, 0x10)


def flip_compression_method(path: Path, member_suffix: str = "data/0") -> None:
    """Issue 20's offset-2882 attack: stored (0) becomes method 1, which no reader supports."""
    flip_at(path, central_entry(path, member_suffix) + CENTRAL_COMPRESSION_METHOD, 0x01)


def truncate(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def assert_refused(rc: int, err: str, words: str, prog: str, left_behind: list[Path]) -> None:
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"{prog}: error:") and words in lines[0], lines
    assert not [p for p in left_behind if p.exists()], left_behind
