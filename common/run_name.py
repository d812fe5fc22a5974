"""Run names: the folder names under runs/ that every command (and the Makefile's shell lines)
may take. A safe character set, so that a name never reaches a shell as code
(``train-min-zz;touch PWNED;`` is refused, not run) and is the same word for make and the shell.
"""
from __future__ import annotations

import re
from pathlib import Path

from common.cli import UserError

PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
"""a letter or digit, then letters, digits, '.', '_', '-': 100 characters at most"""
RULE = "letters, digits, '.', '_' and '-', starting with a letter or digit, 100 at most"


class BadRunName(UserError, ValueError):
    """A run name outside the safe set; the message names it and the rule."""


def is_run_name(name: object) -> bool:
    return isinstance(name, str) and PATTERN.fullmatch(name) is not None


def check_run_name(name: str, what: str = "name") -> str:
    """``name`` when it is a safe run name, else BadRunName (one line).

    >>> check_run_name("train-min-20260101-120000-s0")
    'train-min-20260101-120000-s0'
    >>> try: check_run_name("zz;touch PWNED;")
    ... except BadRunName as exc: print(exc)
    name: 'zz;touch PWNED;' is not a run name (letters, digits, '.', '_' and '-', starting with a letter or digit, 100 at most)
    """
    if not is_run_name(name):
        raise BadRunName(f"{what}: {name!r} is not a run name ({RULE})")
    return name


def run_dir_arg(text: str) -> Path:
    """An argparse ``type`` for a run folder: the folder's own name must be a safe run name."""
    import argparse

    path = Path(text)
    try:
        check_run_name(path.resolve().name, str(path))
    except BadRunName as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return path
