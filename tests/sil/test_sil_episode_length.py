"""The SIL flies the run's own episodes: the length the run trained and was evaluated with (its
config.json), not the plant's default (a pendulum trained on 500-step episodes was flown for 250)."""
from __future__ import annotations

import json
import subprocess
import sys

from plants.systems import get_system
from sim.sil.harness import SilConfig, run_sil
from tests.firmware.conftest import ROOT
from training.config import TrainConfig, run_episode_steps
from training.untrained_run import make_run

NAME = "tests.plants.pendulum"


def test_episode_steps_come_from_the_run_config(tmp_path):
    system = get_system(NAME)
    default = round(system.default_episode_seconds / system.control_dt())
    assert TrainConfig(system=NAME).episode_steps(system) == default
    assert TrainConfig(system=NAME, episode_seconds=0.4).episode_steps(system) == round(0.4 / system.control_dt())
    assert run_episode_steps(tmp_path, system) == default  # no config.json: the plant's default


def test_the_harness_flies_the_runs_episode_length(tmp_path):
    run = make_run(tmp_path / "pend", hidden=(8,), group="none", seed=2, system=NAME)
    config = json.loads((run / "config.json").read_text())
    config["episode_seconds"] = 0.3
    (run / "config.json").write_text(json.dumps(config))
    export = tmp_path / "export"
    proc = subprocess.run([sys.executable, "-m", "export", str(run), "--out", str(export),
                           "--no-cost", "--quiet"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    system = get_system(NAME)
    runs, _ = run_sil(SilConfig(run_dir=run, policy_dir=export, episodes=2, tiers=("torch", "c")))
    expected = round(0.3 / system.control_dt())
    assert expected != round(system.default_episode_seconds / system.control_dt())
    assert [len(e.commands) for e in runs["c"].episodes] == [expected, expected]


def test_the_plots_are_labelled_from_the_systems_own_names():
    """trajectories.png's rows come from the system: the pendulum's theta (wrapped) and torque,
    not the cartpole's "x [m]" / "theta [rad]" / "force [N]"."""
    import numpy as np

    from sim.sil.report import plot_rows

    rows = plot_rows(get_system(NAME))
    assert [label for label, _ in rows] == ["theta [rad]", "torque [N m]", "|da| (action units)"]

    class Episode:
        states = np.array([[3 * np.pi / 2, 9.0], [0.1, 0.0]])

    np.testing.assert_allclose(rows[0][1](Episode), [-np.pi / 2, 0.1])
