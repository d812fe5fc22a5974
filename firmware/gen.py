"""The build's link step (``make firmware`` runs it), the same as ``python -m firmware.gen_link``.

    python -m firmware.gen --policy-dir build/export/<run> --out DIR
    python -m firmware.gen --system NAME --out DIR
"""
from __future__ import annotations

import sys

from firmware.gen_link import generate, run_cli

__all__ = ["generate", "main"]


def main(argv: list[str] | None = None) -> int:
    return run_cli("gen", __doc__, generate, argv)


if __name__ == "__main__":
    sys.exit(main())
