"""The one place the SIL asks what kind of link a plant has (contract C4 of issue 21): the
system declares it (``System.link``, resolved by ``plants.link.resolve_link``)."""
from __future__ import annotations


def actuator_protocol(system) -> str | None:
    """"mit": the controller commands actuators over the MIT protocol, and the SIL puts a
    simulated-actuator stage between it and the plant; None: policy-action frames."""
    from plants.link import resolve_link

    return resolve_link(system).actuator_protocol
