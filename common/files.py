"""Reading the project's JSON files with one-line errors (every entry point reads some)."""
from __future__ import annotations

import json
from pathlib import Path

from common.cli import UserError


class BadFile(UserError, ValueError):
    """A file that exists but cannot be used; the message names it and the problem."""


def read_json(path: Path, keys: dict[str, type | tuple[type, ...]] | None = None) -> dict:
    """A JSON object from ``path``; ``keys``: required keys and their types, checked too.

    >>> import tempfile; p = Path(tempfile.mkdtemp()) / "r.json"; _ = p.write_text('{"n": "7"}')
    >>> try: read_json(p, {"n": int})
    ... except BadFile as exc: print(str(exc).split("/")[-1])
    r.json: "n" is a str, not int
    """
    path = Path(path)
    try:
        d = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise BadFile(f"{path}: not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise BadFile(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(d, dict):
        raise BadFile(f"{path}: not a JSON object")
    for key, types in (keys or {}).items():
        if key not in d:
            raise BadFile(f"{path}: no {key!r} entry")
        types = types if isinstance(types, tuple) else (types,)
        value = d[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            names = " or ".join("null" if t is type(None) else t.__name__ for t in types)
            raise BadFile(f"{path}: \"{key}\" is a {type(value).__name__}, not {names}")
    return d
