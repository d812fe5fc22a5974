"""The task digest moves with every value the task computes with (a reward weight, the MJCF) and
with nothing else (a help text), and is the same on every call."""
import dataclasses

import numpy as np

import plants.systems.quadruped as quadruped
from plants.systems import get_system
from plants.task_digest import task_constants, task_digest


def test_the_digest_follows_the_constants_and_the_model(monkeypatch, tmp_path):
    system = get_system("quadruped")
    base = task_digest(system)
    assert task_digest(get_system("quadruped")) == base and len(base) == 16
    assert {"W_APEX", "S_APEX", "SKETCH_GAIN", "Z_CMD_RANGE", "OBS_SCALES"} <= set(task_constants(system))

    monkeypatch.setattr(quadruped, "W_APEX", quadruped.W_APEX * (1 + 1e-12))
    assert task_digest(system) != base
    monkeypatch.undo()
    monkeypatch.setattr(quadruped, "SKETCH_AMPLITUDE", quadruped.SKETCH_AMPLITUDE + np.eye(1, 12)[0])
    assert task_digest(system) != base
    monkeypatch.undo()
    assert task_digest(system) == base

    monkeypatch.setattr(quadruped, "METRIC_HELP", {"accurate_jump": "reworded"})
    assert task_digest(system) == base  # a help text is no value of the task

    model = tmp_path / "quadruped.xml"
    model.write_bytes(system.mjcf_path.read_bytes().replace(b"<mujoco", b"<mujoco ", 1))
    assert task_digest(dataclasses.replace(system, mjcf_path=model)) != base


def test_each_system_has_its_own_digest():
    assert task_digest(get_system("cartpole")) != task_digest(get_system("quadruped"))
