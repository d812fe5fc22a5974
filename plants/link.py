"""What a plant tells the CAN link about its signals: units, ranges and one line of meaning.

``firmware.gen_link`` turns a system into its DBC (the message set of the link to the policy
firmware). A plant module may define ``LINK = Link(...)`` beside ``SYSTEM``; without one the
link is derived from the system alone (signal names from ``state_names``, full-scale ranges).
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

from plants.system import System

STATE_FULL_SCALE = 128.0
"""default range of a state signal: what a signed 24-bit raw value holds at resolution 2^-16"""
ANGLE_RANGE = 4.0
"""default range of an angle (sent wrapped to [-pi, pi))"""


@dataclass(frozen=True)
class StateSignal:
    low: float
    high: float
    """outside [low, high] the firmware answers the safe action with RANGE"""
    unit: str = ""
    meaning: str = ""
    """one sentence ending in a full stop (the DBC comment starts with it)"""


@dataclass(frozen=True)
class ActionSignal:
    name: str
    """the DBC signal name (upper case)"""
    unit: str = ""
    meaning: str = ""
    """a noun phrase, e.g. "Force on the cart" """


@dataclass(frozen=True)
class StateFrame:
    name: str
    """DBC message name, SIM_STATE_..."""
    comment: str
    """what it carries, one sentence; the resolution and not-available text follows"""


@dataclass(frozen=True)
class Link:
    state: tuple[StateSignal, ...]
    """one per state entry, in state order"""
    actions: tuple[ActionSignal, ...]
    """one per action entry"""
    state_frames: tuple[StateFrame, ...] = ()
    """names of the state frames (two state signals each); empty: SIM_STATE_0, SIM_STATE_1, ..."""
    state_frame_comments: tuple[str, ...] = ()
    """full comment per state frame, replacing the generated one (keeps an existing link's text)"""


def default_link(system: System) -> Link:
    state = tuple(StateSignal(-ANGLE_RANGE, ANGLE_RANGE, "rad", f"{name}, sent wrapped to [-pi, pi).")
                  if angle else StateSignal(-STATE_FULL_SCALE, STATE_FULL_SCALE, "", f"{name}.")
                  for name, angle in zip(system.state_names, system.angle_state))
    actions = tuple(ActionSignal(f"ACTION_{i}", "", f"Action {i}") for i in range(system.n_action))
    return Link(state=state, actions=actions)


def link_of(system_name: str) -> tuple[System, Link]:
    """The system called ``system_name`` and its link (its module's ``LINK`` or the default)."""
    from plants.systems import get_system, system_module

    system = get_system(system_name)
    link = getattr(importlib.import_module(system_module(system_name)), "LINK", None)
    if link is None:
        return system, default_link(system)
    if not isinstance(link, Link) or len(link.state) != system.n_state \
            or len(link.actions) != system.n_action:
        raise ValueError(f"system {system_name!r}: LINK must be a plants.link.Link with "
                         f"{system.n_state} state and {system.n_action} action signals")
    return system, link
