"""The one place the SIL asks what kind of link a plant has (contract C4 of issue 21).

Until the System declares its link (``System.link.actuator_protocol``), the answer is derived
from today's definition as the firmware generator derives it (``firmware.gen_legs.is_legged``):
a system whose joints are driven by MIT-protocol motor controllers has the actuator protocol
"mit"; any other talks in policy-action frames (None). At the merge this function becomes
``plants.link.link_of(system.name)[1].actuator_protocol``, and nothing else in sim/ changes.
"""
from __future__ import annotations


def actuator_protocol(system) -> str | None:
    """"mit": the controller commands actuators over the MIT protocol, and the SIL puts a
    simulated-actuator stage between it and the plant; None: policy-action frames."""
    from firmware.gen_legs import is_legged

    return "mit" if is_legged(system) else None
