"""Issue 21 item 4: one SIL command for every system. ``python -m sim.sil RUN`` flies a
quadruped run (a link with an actuator protocol) through the same loop as the cartpole's, behind
the simulated-actuator stage, after training's PD as the reference; the kind is asked in one
place (sim/sil/plant_link.py); what only the policy-action link has is refused in one line."""
from __future__ import annotations

import subprocess
import sys

import pytest

from plants.systems import get_system
from sim.sil.plant_link import actuator_protocol
from tests.firmware.conftest import ROOT, quadruped_export  # noqa: F401  (a fixture)


def test_the_link_names_its_actuator_protocol():
    assert actuator_protocol(get_system("quadruped")) == "mit"
    assert actuator_protocol(get_system("cartpole")) is None
    assert actuator_protocol(get_system("tests.plants.pendulum")) is None


def _sil(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "sim.sil", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


def test_one_command_flies_the_quadruped_behind_its_actuators(quadruped_export, tmp_path):
    run, export = quadruped_export
    out = tmp_path / "out"
    proc = _sil(run, "--policy-dir", export, "--tiers", "torch,c", "--episodes", "2",
                "--episode-steps", "6", "--out", out)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = [line.split()[:3] for line in proc.stdout.splitlines()[2:5]]
    # training's PD, then the two tiers over the motors: 2 episodes of 6 steps each
    assert rows == [["train-pd", "2", "12"], ["torch", "2", "12"], ["c", "2", "12"]], proc.stdout
    head = proc.stdout.splitlines()[1].split()
    assert head[3:] == list(get_system("quadruped").success_metrics)  # the system's own metrics
    assert "torch vs c flown apart: 2/2 episodes of equal length" in proc.stdout
    assert (out / "summary.txt").read_text().splitlines()[0] == proc.stdout.splitlines()[1]
    assert (out / "trajectories.png").stat().st_size > 0


@pytest.mark.parametrize("flag", ["--realtime", "--faults", "--bench"])
def test_what_only_a_policy_action_link_has_is_one_line(quadruped_export, tmp_path, flag):
    run, export = quadruped_export
    proc = _sil(run, "--policy-dir", export, "--tiers", "c", "--episodes", "1",
                "--episode-steps", "2", "--out", tmp_path / "out", flag)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "quadruped" in proc.stderr and flag.lstrip("-") in proc.stderr.replace("real time",
                                                                                    "realtime")
    assert not (tmp_path / "out").exists()
