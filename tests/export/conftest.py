"""Fixtures for the export tests: a run directory made on the spot (no trained run needed).

The actor is an untrained SB3 PPO MlpPolicy (actor [14], critic [64, 64], ELU) on the batched
cartpole, with its weights redrawn larger (seeded) so that hidden units take both ELU branches
and the output reaches the clip limits: parity must not depend on training quality, but it
should exercise every branch.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from training.untrained_run import make_run  # noqa: F401


@pytest.fixture(scope="session")
def run_dir(tmp_path_factory) -> Path:
    return make_run(tmp_path_factory.mktemp("runs") / "fixture-1x14")


@pytest.fixture(scope="session")
def exported(run_dir, tmp_path_factory):
    """The fixture run exported with the cost report (ARM builds + emulation): ~10 s, once."""
    from export.pipeline import export
    from export.sources import load_run

    return export(load_run(run_dir), tmp_path_factory.mktemp("export") / "fixture-1x14")


@pytest.fixture(scope="session")
def deployable(run_dir):
    from export.deployable import DeployablePolicy
    from plants.systems import get_system
    from common.actor_file import load_actor

    mlp, meta = load_actor(run_dir / "actor.pt")
    return DeployablePolicy(get_system("cartpole"), meta["augmentation_group"], mlp)


@pytest.fixture(scope="session")
def cpolicy(exported):
    from export.measure.cpolicy import CPolicy

    return CPolicy.build(exported.out_dir)



@pytest.fixture
def build_c(tmp_path):
    """source -> CPolicy of its bare export (no cost report), the checks of test_formats*."""
    from export.measure.cpolicy import CPolicy
    from export.pipeline import export

    def build(source, name="policy"):
        return CPolicy.build(export(source, tmp_path / name, cost=False).out_dir)

    return build
