"""Registered plants, found by name: every module in this package that defines ``SYSTEM`` is one.

Adding a plant is one module and its model here; nothing else names it. A plant that lives
elsewhere (a user's package, the test tree) is named by its dotted module path, e.g.
``--system tests.plants.pendulum``: that module must define ``SYSTEM`` too.

A system's name is the one it is registered by (``registered_name``), whatever its ``SYSTEM``
says: every stage records that name and finds the plant by it again (an export of
``tests.plants.pendulum`` says so, and ``make firmware`` finds it).
"""
from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from typing import Mapping

from plants.augment import rescaled
from plants.system import System


def _builtin_names() -> tuple[str, ...]:
    return tuple(sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_")))


SYSTEM_NAMES = _builtin_names()
"""the plants that ship with the toolchain"""


DEFAULT_SCALE_READING = "spec"
"""the augmentation scales exactly as the system declares them"""


def system_module(name: str) -> str:
    """The module that defines the system called ``name``."""
    return f"{__name__}.{name}" if name in SYSTEM_NAMES else name


def registered_name(name: str) -> str:
    """The name a system is found by: a built-in's short name (also for its dotted path), else
    the dotted module path.

    >>> registered_name("plants.systems.cartpole"), registered_name("tests.plants.pendulum")
    ('cartpole', 'tests.plants.pendulum')
    """
    prefix = f"{__name__}."
    tail = name[len(prefix):] if name.startswith(prefix) else None
    return tail if tail in SYSTEM_NAMES else name


def _module(name: str):
    module_name = system_module(name)
    if name not in SYSTEM_NAMES and "." not in name:
        raise ValueError(f"unknown system {name!r}; known systems: {list(SYSTEM_NAMES)} "
                         "(or a dotted module path that defines SYSTEM)")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"system {name!r}: cannot import {module_name} ({exc})") from None
    if not isinstance(getattr(module, "SYSTEM", None), System):
        raise ValueError(f"system {name!r}: {module_name} defines no SYSTEM (a plants.system.System)")
    return module


def scale_readings(name: str) -> dict[str, Mapping[str, float]]:
    """A system's readings of its augmentation scales: name -> {augmentation: scale} overrides
    of the declared scales (a module may define ``SCALE_READINGS``; "spec" is always one)."""
    return {DEFAULT_SCALE_READING: {}, **getattr(_module(name), "SCALE_READINGS", {})}


def get_system(name: str, scale_reading: str = DEFAULT_SCALE_READING) -> System:
    """The system definition called ``name`` (a built-in name or a dotted module path), its
    augmentation scales as ``scale_reading`` reads them, named as it is registered."""
    system = _module(name).SYSTEM
    readings = scale_readings(name)
    if scale_reading not in readings:
        raise ValueError(f"system {name!r}: unknown scale reading {scale_reading!r}; "
                         f"choose from {list(readings)}")
    changes: dict = {}
    if system.name != registered_name(name):
        changes["name"] = registered_name(name)
    if readings[scale_reading]:
        changes["augmentations"] = rescaled(system.augmentations, readings[scale_reading])
    return dataclasses.replace(system, **changes) if changes else system


def is_known(name: str) -> bool:
    """Whether ``get_system(name)`` would find a system (without raising)."""
    try:
        get_system(name)
    except ValueError:
        return False
    return True
