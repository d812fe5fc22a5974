"""Session-wide fixtures. ``e2e_run_dir`` trains the ``make train-min`` recipe from scratch once
per test session; the end-to-end test asserts its outcome and the SIL tests fly its policy."""
from __future__ import annotations

from pathlib import Path

import pytest

from training.config import TrainConfig
from training.presets import PRESETS
from training.run import RunResult, Trainer

E2E_MAX_ENV_STEPS = 20_000_000
"""budget of the end-to-end run; train-min's recipe has needed about 2.6M steps"""


@pytest.fixture(scope="session")
def e2e_result(tmp_path_factory) -> RunResult:
    cfg = TrainConfig(**PRESETS["train-min"], preset="train-min", name="e2e-train-min",
                      runs_dir=tmp_path_factory.mktemp("e2e"), progress=False,
                      tensorboard=False, max_env_steps=E2E_MAX_ENV_STEPS)
    return Trainer(cfg).run()


@pytest.fixture(scope="session")
def e2e_run_dir(e2e_result) -> Path:
    return e2e_result.run_dir
