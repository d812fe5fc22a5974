"""Atomic artefact writes: a reader (or the next run after a kill -9) sees the old file or the
new one, never half of one. The data goes to a temporary file beside the destination (same
filesystem, so ``os.replace`` is atomic), is flushed to disk, then renamed over it. A temporary
left by a killed process is removed by the next write of the same file."""
from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path
from typing import Iterator

_TMP = ".tmp-"
"""marker in a temporary's name: ``<stem>.tmp-<pid>-<token><suffix>`` beside the destination"""


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def owner_pid(name: str) -> int | None:
    """The pid in a temporary's name made by ``temp_name``, or None."""
    try:
        return int(name.split(_TMP, 1)[1].split("-", 1)[0])
    except (IndexError, ValueError):
        return None


def temp_name(stem: str, suffix: str = "") -> str:
    return f"{stem}{_TMP}{os.getpid()}-{secrets.token_hex(4)}{suffix}"


def remove_stale(folder: Path, stem: str, suffix: str = "") -> None:
    """Remove temporaries of ``stem`` whose writing process is gone (killed mid-write)."""
    import shutil

    for p in Path(folder).glob(f"{stem}{_TMP}*{suffix}"):
        pid = owner_pid(p.name)
        if pid is not None and pid != os.getpid() and not pid_alive(pid):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)


def _fsync(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path to write ``path`` through, for writers that want a file name (torch.save,
    savefig, SB3's save): it keeps the suffix, and replaces ``path`` when the block succeeds.

    >>> import tempfile; d = Path(tempfile.mkdtemp())
    >>> with atomic_path(d / "a.txt") as tmp: _ = tmp.write_text("hi")
    >>> (d / "a.txt").read_text(), [p.name for p in d.iterdir()]
    ('hi', ['a.txt'])
    """
    path = Path(path)
    remove_stale(path.parent, path.stem, path.suffix)
    tmp = path.with_name(temp_name(path.stem, path.suffix))
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    except OSError as exc:  # a failed write (disk full, EFBIG) names no file: name the artefact
        if exc.filename in (None, str(tmp), tmp):
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write(path: Path, data: str | bytes) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        if isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            tmp.write_bytes(data)
