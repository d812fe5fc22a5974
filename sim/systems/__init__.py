"""Registered plants. Add a module here and an entry to SYSTEMS for a new one."""
from __future__ import annotations

from sim.system import System


def get_system(name: str) -> System:
    """The system definition called ``name``; unknown names are refused."""
    if name == "cartpole":
        from sim.systems.cartpole import CARTPOLE

        return CARTPOLE
    raise ValueError(f"unknown system {name!r}; known systems: ['cartpole']")


SYSTEM_NAMES = ("cartpole",)
