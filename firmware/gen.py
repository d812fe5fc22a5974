"""The firmware's link for any system: the buses of a legged PD system (``firmware.gen_legs``:
tplegs.dbc, tplegs.h/.c, tplegs_link.h) or else the policy link (``firmware.gen_link``:
tinypolicy.dbc, tpcan.h/.c, tplink.h). The build (``make firmware``) runs this; the other kind's
files are removed from the output folder, so the build sees one.

    python -m firmware.gen --policy-dir build/export/<run> --out DIR
    python -m firmware.gen --system NAME --out DIR
"""
from __future__ import annotations

import sys
from pathlib import Path

from firmware import gen_legs, gen_link


def generate(system_name: str, out_dir: Path) -> list[Path]:
    from plants.systems import get_system

    legged = gen_legs.is_legged(get_system(system_name))
    stale = (gen_link.DBC_NAME, "tpcan.h", "tpcan.c", "tplink.h") if legged else \
        (gen_legs.DBC_NAME, "tplegs.h", "tplegs.c", "tplegs_link.h")
    for name in stale:
        (out_dir / name).unlink(missing_ok=True)
    return (gen_legs.generate if legged else gen_link.generate)(system_name, out_dir)


def main(argv: list[str] | None = None) -> int:
    return gen_link.run_cli("gen", __doc__, generate, argv)


if __name__ == "__main__":
    sys.exit(main())
