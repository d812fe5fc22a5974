"""Requests the user sizes (episodes, steps per episode) checked against memory before anything
is allocated: ``--episodes 1000000000`` is one line naming the flag, not numpy's MemoryError
traceback after a minute of work."""
from __future__ import annotations

import os

from common.cli import UserError

SHARE = 0.5
"""the part of the available memory one request may take (the rest: the libraries, the OS)"""


class RequestTooLarge(UserError, ValueError):
    """A request whose arrays would not fit in memory; the message names the flag."""


def available_bytes() -> int:
    """MemAvailable of /proc/meminfo (what can be allocated without swapping), else the free
    physical pages."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def _size(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if n < 1024 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError


def check_request(what: str, nbytes: int, available: int | None = None) -> None:
    """Refuse (RequestTooLarge, one line) a request of ``nbytes`` over SHARE of the memory
    available; ``what`` names it as the user asked (``--episodes 1000000000``).

    >>> check_request("--episodes 10", 10 * 800, available=2**30)
    >>> try: check_request("--episodes 1000000000", 10**9 * 800, available=2**30)
    ... except RequestTooLarge as exc: print(exc)
    --episodes 1000000000: needs about 745.1 GB of memory, 1.0 GB is available; ask for less
    """
    available = available_bytes() if available is None else available
    if nbytes > SHARE * available:
        raise RequestTooLarge(f"{what}: needs about {_size(nbytes)} of memory, "
                              f"{_size(available)} is available; ask for less")
