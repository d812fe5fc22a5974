"""ARCHITECTURE.md matches the code: every production source file is named in it, and every
repository path it names exists.

A production source file is a ``.py``, ``.c``, ``.h``, ``.in``, ``.ld``, ``.mk`` or ``.dbc``
file under one of the packages (from ``git ls-files``, or a walk that skips build outputs where
git is not available). It is named when the document contains its path, or a shorter tail of
its path (``host/main.c``, ``motor_loop.py``) that no other production file ends with; an
``__init__.py`` is named by its package's folder (``export/formats/``).

A path named by the document is a backticked word that looks like ``dir/file.ext`` or
``dir/``. One that starts at a top-level entry of the repository (``export/``, ``tests/``,
``docs/``) must exist there; a shorter one (``host/main.c``, ``sim/sil/``) must be the tail of
a repository path. Placeholders (``runs/<name>/``), brace lists and what the tools write
(``build/...``, ``runs/...``) are left alone; ``*`` is a glob.
"""
from __future__ import annotations

import fnmatch
import os
import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "ARCHITECTURE.md"
PACKAGES = ("common", "plants", "training", "export", "firmware", "sim", "reports")
SOURCE_EXT = (".py", ".c", ".h", ".in", ".ld", ".mk", ".dbc")
OUTPUT_ROOTS = {"build", "runs"}
SKIP_DIRS = {"__pycache__", "build", "runs", ".git", ".venv", ".pytest_cache", "node_modules"}

_PATH_WORD = re.compile(r"[A-Za-z0-9_.*-]+(?:/[A-Za-z0-9_.*-]+)*/?")


def repo_files(root: Path = ROOT) -> list[str]:
    """Every file of the repository, relative and with '/' (tracked files when git answers)."""
    try:
        out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                              "--exclude-standard"], cwd=root, capture_output=True,
                             check=True, timeout=60).stdout.decode()
        files = [f for f in out.split("\0") if f and (root / f).exists()]
        if files:
            return sorted(files)
    except (OSError, subprocess.SubprocessError):
        pass
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS and not d.endswith(".egg-info")]
        rel = Path(dirpath).relative_to(root)
        found += [(rel / f).as_posix() for f in filenames]
    return sorted(found)


def production_sources(files: list[str]) -> list[str]:
    return [f for f in files if f.split("/", 1)[0] in PACKAGES and "/" in f
            and f.endswith(SOURCE_EXT)]


def _contains(text: str, word: str) -> bool:
    """``word`` in ``text``, not as part of a longer name (``main.c`` is not in ``legs_main.c``,
    ``policy.c`` not in ``policy.c.in``); a '/' before it is allowed (a tail of a longer path)."""
    pattern = r"(?<![A-Za-z0-9_.-])" + re.escape(word) + r"(?![A-Za-z0-9_]|\.[A-Za-z0-9])"
    return re.search(pattern, text) is not None


def _tails(path: str) -> list[str]:
    parts = path.split("/")
    return ["/".join(parts[i:]) for i in range(len(parts))]


def unnamed_sources(doc: str, sources: list[str]) -> list[str]:
    missing = []
    for path in sources:
        parts = path.split("/")
        if parts[-1] == "__init__.py":
            package = "/".join(parts[:-1])
            named = _contains(doc, path) or _contains(doc, package + "/")
        else:
            unique = [t for t in _tails(path)
                      if sum(1 for s in sources if s == t or s.endswith("/" + t)) == 1]
            named = any(_contains(doc, t) for t in unique)
        if not named:
            missing.append(path)
    return missing


def named_paths(doc: str) -> list[str]:
    """The path-like words the document names in backticks."""
    words = []
    for span in re.findall(r"`([^`\n]+)`", doc):
        for word in span.split():
            word = word.rstrip(",;:)")
            if "/" not in word or "<" in word or "{" in word or not _PATH_WORD.fullmatch(word):
                continue
            if word.split("/", 1)[0] in OUTPUT_ROOTS:
                continue
            if word.endswith("/") or "." in word.rsplit("/", 1)[-1]:
                words.append(word)
    return sorted(set(words))


def dangling_paths(doc: str, files: list[str]) -> list[str]:
    top_level = {f.split("/", 1)[0] for f in files}
    dirs = {"/".join(f.split("/")[:i]) for f in files for i in range(1, f.count("/") + 1)}
    missing = []
    for word in named_paths(doc):
        want = word.rstrip("/")
        pool = dirs if word.endswith("/") else dirs | set(files)
        if want.split("/", 1)[0] not in top_level:  # a tail: match it at any depth
            want = "*/" + want
        ok = any(fnmatch.fnmatchcase(f, want) for f in pool)
        if not ok:
            missing.append(word)
    return missing


def test_every_production_source_file_is_named():
    files = repo_files()
    sources = production_sources(files)
    assert len(sources) > 100, f"found only {len(sources)} source files: is the walk right?"
    missing = unnamed_sources(DOC.read_text(), sources)
    assert not missing, (f"{len(missing)} of {len(sources)} production source files are named "
                         "nowhere in ARCHITECTURE.md:\n  " + "\n  ".join(missing))


def test_every_path_named_exists():
    missing = dangling_paths(DOC.read_text(), repo_files())
    assert not missing, ("ARCHITECTURE.md names paths that do not exist:\n  "
                         + "\n  ".join(missing))


def test_the_checks_catch_what_they_are_for():
    sources = ["firmware/ports/host/main.c", "firmware/ports/m4/main.c",
               "firmware/ports/m4/legs_main.c", "export/formats/__init__.py",
               "export/templates/policy.c.in"]
    doc = "`legs_main.c`, `host/main.c`, `policy.c`, `formats/`, `tests/nothing.py`, `m5/main.c`"
    assert unnamed_sources(doc, sources) == ["firmware/ports/m4/main.c",
                                             "export/formats/__init__.py",
                                             "export/templates/policy.c.in"]
    files = sources + ["tests/test_layers.py"]
    doc += (" `runs/<name>/` `build/export/x.h` `export/templates/*.in` `firmware/ports/`"
            " `tests/test_layers.py` `ports/m4/` `tinypolicy/System-v0` `templates/nothing/`")
    assert dangling_paths(doc, files) == ["m5/main.c", "templates/nothing/", "tests/nothing.py"]
