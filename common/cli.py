"""The error boundary of every command-line entry point.

An expected failure (bad input, a refused request, a file that cannot be read or written) is one
line on stderr, ``<prog>: error: <file>: <problem>``, and exit status 2; the traceback is shown
only with ``--debug`` or ``TINYPOLICY_DEBUG=1``. An unexpected exception is a bug: one line
saying so, exit status 1 (the bad-input tests assert 2, so a missing check shows up there).

    def main(argv=None) -> int:
        return cli.run("python -m export", _main, argv)
"""
from __future__ import annotations

import argparse
import os
import sys
import traceback
import warnings
from typing import Callable, Sequence

DEBUG_ENV = "TINYPOLICY_DEBUG"
DEBUG_FLAG = "--debug"
DEBUG_HELP = f"show the traceback of an error (or set {DEBUG_ENV}=1)"


class UserError(Exception):
    """An expected failure; its message is one line naming the file (or field) and the problem.
    Each stage's error class derives from it (ExportError, ConfigError, RunError, ...)."""


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` as one line; an OSError as ``<file>: <reason>``."""
    if isinstance(exc, OSError) and exc.strerror:
        names = [str(n) for n in (exc.filename, exc.filename2) if n is not None]
        text = f"{' -> '.join(names)}: {exc.strerror}" if names else exc.strerror
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(part.strip() for part in text.splitlines() if part.strip())


SEE_HELP = "(see --help)"


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line, ``<name>: error: <problem> (see --help)``, exit 2,
    instead of the usage block; ``name`` defaults to ``prog``."""

    def __init__(self, *args, name: str | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.name = name

    def error(self, message: str):
        print(f"{self.name or self.prog}: error: {one_line(ValueError(message))} {SEE_HELP}",
              file=sys.stderr)
        sys.exit(2)


def fold_box(text: str) -> str:
    """The message of a boxed error (tyro's, drawn by rich with or without a box): its title and
    text up to the rule after it, as one line.

    >>> fold_box("╭─ Value error ──╮\\n│ Error parsing --n: 'x' │\\n│ ──── │\\n│ helptext │\\n╰──╯")
    "Value error: Error parsing --n: 'x'"
    """
    parts = []
    for n, raw in enumerate(text.strip().splitlines()):
        line = raw.strip()
        if n == 0:  # the title in the top border (rich draws ASCII when it cannot draw lines)
            parts.append(line.strip("╭╮+-─ "))
            continue
        line = line.strip("│|").strip()
        if line and set(line) <= set("─-=+╰╯ "):  # a rule: after the text, the rest is help
            if len(parts) > 1:
                break
            continue
        if line and not line.startswith("For full helptext"):
            parts.append(line)
    parts = [p for p in parts if p]
    if not parts:
        return one_line(ValueError(text))
    if len(parts) > 1 and parts[1].startswith(parts[0]):  # the title repeated as the text
        parts = parts[1:]
    return parts[0] + (": " + " ".join(parts[1:]) if len(parts) > 1 else "")


def debug_requested(argv: Sequence[str]) -> bool:
    return DEBUG_FLAG in argv or os.environ.get(DEBUG_ENV, "") not in ("", "0")


def run(prog: str, main: Callable[[list[str]], int], argv: Sequence[str] | None = None,
        expected: tuple[type[BaseException], ...] = ()) -> int:
    """Call ``main(argv)`` (``--debug`` taken off argv) inside the boundary; its return value is
    the exit status. ``expected``: more exception types that count as expected failures."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = debug_requested(argv)
    argv = [a for a in argv if a != DEBUG_FLAG]
    # a library's warnings (torch's deprecations) are shown after the command, and dropped on
    # a refusal (exit 2), whose one line is the whole answer
    with warnings.catch_warnings(record=True) as caught:
        rc = _guarded(prog, main, argv, expected, debug)
    if rc != 2 or debug:
        for w in caught:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return rc


def _guarded(prog: str, main: Callable[[list[str]], int], argv: list[str],
             expected: tuple[type[BaseException], ...], debug: bool) -> int:
    try:
        return main(argv)
    except BrokenPipeError:  # stdout closed early (`| head`): not an error of the input
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except (UserError, OSError, *expected) as exc:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug, not bad input: still one line unless asked for more
        if debug:
            traceback.print_exc()
        print(f"{prog}: internal error: {type(exc).__name__}: {one_line(exc)} "
              f"(rerun with {DEBUG_FLAG} or {DEBUG_ENV}=1 for the traceback)", file=sys.stderr)
        return 1
