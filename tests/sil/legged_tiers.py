"""Shared set-up of the legged firmware and PIL tiers' tests: build one make target of the legged
firmware for the quadruped export, and fly a tier (its C shadow beside it) on short seeded
episodes."""
from __future__ import annotations

from firmware.gen_legs import LegLink
from sim.sil.actuated import CJointTier, fly_tier
from sim.sil.harness import load_actuated
from tests.firmware.conftest import make


def build_legged(quadruped_export, tmp_path_factory, target: str, artefact: str):
    """(system, group, cstep, export dir, built artefact) of ``make target`` for the export."""
    run, export = quadruped_export
    build = tmp_path_factory.mktemp(f"legs_{target.replace('-', '_')}")
    make(target, POLICY_DIR=str(export), FW_BUILD=str(build))
    system, group, _mlp, cstep = load_actuated(run, export)
    return system, group, cstep, export, build / export.name / artefact


def fly_legged(built, tier_class, steps: int, episodes: int = 1, faults=None):
    """fly_tier's result for ``tier_class(artefact, link, C shadow, faults=...)``, seed 5."""
    from export.measure.cpolicy import CStep

    system, group, _cstep, export, artefact = built
    link = LegLink(system)
    return fly_tier(system, lambda task, s: tier_class(
        artefact, link, CJointTier(CStep.build(export)), faults=faults), group, episodes, seed=5,
        episode_steps=steps)
