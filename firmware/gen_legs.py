"""The legged link's former entry point, kept for the SIL and tests that name it: the
generator is ``python -m firmware.gen_link``; this one refuses a link without an actuator
protocol.

    python -m firmware.gen_legs --system quadruped --out DIR
"""
from __future__ import annotations

import sys
from pathlib import Path

from firmware import gen_link
from firmware.link_actuators import LegLink, is_legged, leg_link

__all__ = ["LegLink", "is_legged", "leg_link", "generate", "main"]


def generate(system_name: str, out_dir: Path) -> list[Path]:
    leg_link(system_name)  # refuses a system whose link has no actuator protocol
    return gen_link.generate(system_name, out_dir)


def main(argv: list[str] | None = None) -> int:
    return gen_link.run_cli("gen_legs", __doc__, generate, argv, policy_dir=False)


if __name__ == "__main__":
    sys.exit(main())
