"""A run folder (runs/<name>/): the files a training writes there, and the lock it holds.

The lock is ``fcntl.flock`` on ``LOCK`` inside the folder, held for the life of the training
process: a second training (or a ``--resume``) of the same run is refused with the holder's pid,
and a lock left by a killed process does not block, because the kernel drops it with the process.
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path

from common.cli import UserError
from common.outputs import remove_named

RUN_FILES = ("model.zip", "actor.pt", "checkpoint.json", "metrics.csv", "curve.png", "tb")
"""what a run writes besides config.json (removed when a run without a checkpoint restarts)"""
LOCK = ".lock"
"""held (flock) while a process trains in the folder; holds that process's pid"""
WRITTEN = ("config.json", *RUN_FILES)
"""what restarting a run from nothing removes: all a training writes there but the lock (which
another process may hold: removing it would let a third one in beside it)"""


class RunLocked(UserError):
    """Another process is training in the run folder."""


def lock(run_dir: Path) -> int:
    """Take the run folder's lock for this process (the folder is created); returns the open
    descriptor, which holds the lock until it is closed or the process ends. RunLocked names the
    holder's pid when another process has it."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = run_dir / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise RunLocked(f"{run_dir}: another training (pid {holder}) is running in this run "
                        f"folder; wait for it or choose another --name") from None
    except OSError:
        os.close(fd)
        raise
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def clear(run_dir: Path) -> None:
    """Remove what a training wrote into ``run_dir``; anything else a user put there stays."""
    remove_named(run_dir, WRITTEN)


def remove_lock(run_dir: Path) -> None:
    """Remove the lock file of a folder this process created and still holds (a refusal before
    any work), and the folder with it when nothing else is there."""
    remove_named(run_dir, (LOCK,))
