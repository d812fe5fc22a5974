"""The export a firmware binary was built from: ``<binary>.export.json`` beside it, written by
the build (firmware/firmware.mk) once the binary links, holding the export's digest
(``export_sha256`` of its export.json) and the binary's own sha256. The PIL and the SIL's
firmware tier check it before flying, so a binary built from another export (or rebuilt by
other means since) is refused in one line instead of failing late on a differing command.

    python -m firmware.stamp --policy-dir build/export/<run> --binary build/.../firmware.elf
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from common import cli
from common.atomic import atomic_write
from common.cli import UserError
from export.manifest import DIGEST_KEY, file_sha256, is_ours, verify

SUFFIX = ".export.json"


class StampError(UserError, ValueError):
    """A binary without a stamp, or one built from another export."""


def stamp_path(binary: Path) -> Path:
    return Path(binary).with_name(Path(binary).name + SUFFIX)


def policy_digest(policy_dir: Path) -> str | None:
    """The verified export's digest; None for a hand-written policy folder (not an export)."""
    policy_dir = Path(policy_dir)
    try:
        manifest = json.loads((policy_dir / "export.json").read_text())
    except (OSError, ValueError):
        manifest = {}
    if not isinstance(manifest, dict) or not is_ours(manifest):
        return None
    return verify(policy_dir)[DIGEST_KEY]


def write(policy_dir: Path, binary: Path) -> Path:
    path = stamp_path(binary)
    atomic_write(path, json.dumps({"policy_dir": str(policy_dir),
                                   DIGEST_KEY: policy_digest(policy_dir),
                                   "binary_sha256": file_sha256(binary)}, indent=2) + "\n")
    return path


def check(binary: Path, export_sha256: str, rebuild: str, required: bool = True) -> None:
    """StampError unless ``binary`` was built, as it is now, from the export ``export_sha256``.
    ``required=False``: a binary without a stamp (built by hand) passes."""
    binary, path = Path(binary), stamp_path(binary)
    if not binary.is_file():
        return  # the tier names a missing binary itself
    try:
        stamp = json.loads(path.read_text())
    except FileNotFoundError:
        if not required:
            return
        raise StampError(f"{binary}: no {path.name} beside it naming the export it was built "
                         f"from; {rebuild}") from None
    except (OSError, ValueError) as exc:
        raise StampError(f"{path}: unreadable ({type(exc).__name__}); {rebuild}") from None
    if not isinstance(stamp, dict) or stamp.get("binary_sha256") != file_sha256(binary):
        raise StampError(f"{binary}: changed since {path.name} was written (another build); "
                         f"{rebuild}")
    if stamp.get(DIGEST_KEY) != export_sha256:
        raise StampError(f"{binary} was built from another export ({DIGEST_KEY} "
                         f"{str(stamp.get(DIGEST_KEY))[:12]}, this one's is {export_sha256[:12]}, "
                         f"built from {stamp.get('policy_dir')}); {rebuild}")


def _main(argv: list[str]) -> int:
    ap = cli.ArgumentParser(prog="python -m firmware.stamp", name="stamp",
                            description=__doc__.split("\n")[0])
    ap.add_argument("--policy-dir", type=Path, required=True)
    ap.add_argument("--binary", type=Path, required=True)
    a = ap.parse_args(argv)
    write(a.policy_dir, a.binary)
    return 0


def main(argv: list[str] | None = None) -> int:
    return cli.run("stamp", _main, argv)


if __name__ == "__main__":
    sys.exit(main())
