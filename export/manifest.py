"""export.json as the seal of an export: the sha256 of every file the export wrote (``files``)
and of the manifest itself (``export_sha256``, which therefore names the whole export). Every
stage that trusts an export (the SIL's C tier, the firmware build, the PIL) calls ``verify``
before any work, so a file edited, swapped or damaged after the export is refused, named.

Light on purpose (no torch, no numpy): the firmware build calls it before compiling."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from export.errors import ExportError

MANIFEST = "export.json"
DIGEST_KEY = "export_sha256"
"""sha256 of the manifest's canonical JSON without this key: the export's one name"""
FILES_KEY = "files"
"""file name -> sha256 of every file the export wrote, export.json aside"""


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def manifest_digest(manifest: dict) -> str:
    """sha256 of ``manifest`` (without its own digest) as sorted, compact JSON.

    >>> manifest_digest({"b": 1, "a": [2]}) == manifest_digest({"a": [2], "b": 1, DIGEST_KEY: "x"})
    True
    """
    body = {k: v for k, v in manifest.items() if k != DIGEST_KEY}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":"))
                          .encode()).hexdigest()


def seal(manifest: dict, folder: Path) -> dict:
    """``manifest`` with the digests of every file in ``folder`` (but export.json) and its own."""
    folder = Path(folder)
    files = {p.name: file_sha256(p) for p in sorted(folder.iterdir())
             if p.is_file() and p.name != MANIFEST}
    sealed = {**manifest, FILES_KEY: files}
    sealed[DIGEST_KEY] = manifest_digest(sealed)
    return sealed


def is_ours(manifest: dict) -> bool:
    """Written by this toolchain's export (a hand-written policy folder's export.json is not)."""
    return str(manifest.get("generator", "")).startswith("tinypolicy export")


def verify(folder: Path, fix: str | None = None) -> dict:
    """The manifest of ``folder`` once every file it lists has its recorded sha256; otherwise
    ExportError, one line naming the file. ``fix``: what the message tells the user to do."""
    folder = Path(folder)
    fix = fix or f"re-export it (python -m export RUN --out {folder})"
    path = folder / MANIFEST
    try:
        manifest = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise ExportError(f"{folder}: no {MANIFEST} (not an export directory)") from None
    except OSError as exc:
        raise ExportError(f"{path}: cannot read it ({exc.strerror})") from None
    except ValueError as exc:  # JSON or UTF-8
        raise ExportError(f"{path}: not valid JSON ({type(exc).__name__}); {fix}") from None
    if not isinstance(manifest, dict):
        raise ExportError(f"{path}: not an export manifest; {fix}")
    files = manifest.get(FILES_KEY)
    if DIGEST_KEY not in manifest or not isinstance(files, dict):
        raise ExportError(f"{path}: records no file digests (an export from before them); {fix}")
    if manifest[DIGEST_KEY] != manifest_digest(manifest):
        raise ExportError(f"{path}: differs from its own digest ({DIGEST_KEY}): edited or "
                          f"damaged after the export; {fix}")
    for name, digest in sorted(files.items()):
        if not isinstance(name, str) or Path(name).name != name or name == MANIFEST:
            raise ExportError(f"{path}: lists {name!r:.60}, not a file of the export; {fix}")
        try:
            actual = file_sha256(folder / name)
        except FileNotFoundError:
            raise ExportError(f"{folder / name}: missing from the export; {fix}") from None
        except OSError as exc:
            raise ExportError(f"{folder / name}: cannot read it ({exc.strerror})") from None
        if actual != digest:
            raise ExportError(f"{folder / name}: differs from the sha256 that {MANIFEST} records "
                              f"({str(digest)[:12]}, the file's is {actual[:12]}); {fix}")
    return manifest
