"""Session-wide fixtures. ``e2e_run_dir`` trains the ``make train-min`` recipe from scratch once
per test session; the end-to-end test asserts its outcome and the SIL tests fly its policy."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from training.config import TrainConfig
from training.presets import PRESETS
from training.run import RunResult, Trainer

E2E_ACTOR = (14,)
"""The end-to-end test trains ``make train-min`` itself: the 1x14 actor. With the spec scale
reading it could not (5.1-7.4M steps after a seed-dependent plateau, one seed at 55% after
6.2M); with the swapped reading, the 64x64 critic and the adaptive rate capped at 3e-2
(docs/tuning-log.md, #10, #13, #16), seeds 0-9 reached 95% after 1.47-2.95M env steps, seed 0
after 1,474,560 (90 iterations)."""
E2E_MAX_ENV_STEPS = 12_000_000
"""budget of the end-to-end run: about 4x the slowest of the seeds measured"""


E2E_FIXTURES = {"e2e_result", "e2e_run_dir", "sil_run_dir"}
"""a test that asks for one of these (directly or through another fixture) trains or flies the
end-to-end policy"""
SLOW_FIXTURES = {"exported"}
"""the fixture run exported with its ARM cost report (builds and emulation: half a minute)"""


def pytest_collection_modifyitems(items):
    """Mark e2e every test that needs the end-to-end run and slow every test that needs the
    cost-report export, so that make test-fast (``-m "not slow and not e2e"``) never trains
    or builds for ARM, whoever writes the next such test."""
    for item in items:
        used = set(getattr(item, "fixturenames", ()))
        if E2E_FIXTURES & used:
            item.add_marker(pytest.mark.e2e)
        if SLOW_FIXTURES & used:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def e2e_result(tmp_path_factory) -> RunResult:
    cfg = TrainConfig(**{**PRESETS["train-min"], "actor_hidden": E2E_ACTOR}, preset="train-min",
                      name="e2e-train-min", runs_dir=tmp_path_factory.mktemp("e2e"),
                      progress=False, tensorboard=False, max_env_steps=E2E_MAX_ENV_STEPS)
    return Trainer(cfg).run()


@pytest.fixture(scope="session")
def e2e_run_dir(request) -> Path:
    """The end-to-end run; ``TINYPOLICY_E2E_RUN=runs/<name>`` flies an existing run instead, so
    that an edit-test loop on the SIL or the export need not train first."""
    if os.environ.get("TINYPOLICY_E2E_RUN"):
        return Path(os.environ["TINYPOLICY_E2E_RUN"]).resolve()
    return request.getfixturevalue("e2e_result").run_dir
