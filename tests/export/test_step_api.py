"""The step API every export of a system provides (export.step): a cartpole run, a foreign
network exported with the cartpole system and a quadruped run, each driven by one C file that
uses the step API's names alone (built from the sources the export's CMakeLists.txt lists, with
gcc -std=c99 -Wall -Wextra -Wpedantic -Werror), give bit for bit the outputs and return codes of
the step as it was before the API (the cartpole's policy_step of policy.c, the quadruped's
chained step) on the same stored states, and the self-test of the whole step."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from export import cgen, stepref
from export.measure.cpolicy import CPolicy
from export.measure.cpolicy import CStep
from export.deployable import DeployablePolicy
from export.pipeline import edge_states, export
from export.sources import load_run, load_torch_module
from plants.systems import get_system
from training.untrained_run import make_actor_run

FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Werror"]
TOL = 1e-5
DRIVER = r"""/* One controller through the step API alone: the whole step's self-test, then every state
 * read from stdin (the first also resets the context), each tick's rc and outputs to stdout. */
#include <stdio.h>
#include "policy_step.h"

int main(void)
{
    policy_step_ctx_t ctx;
    float state[POLICY_STEP_STATE_DIM];
    float out[POLICY_STEP_OUT_DIM];
    const float self_test = policy_step_self_test();
    int first = 1;

    if (fwrite(&self_test, sizeof self_test, 1, stdout) != 1) {
        return 1;
    }
    while (fread(state, sizeof state, 1, stdin) == 1) {
        int rc;
        if (first) {
            policy_step_reset(&ctx, state);
            first = 0;
        }
        rc = policy_step(&ctx, state, out);
        if (fwrite(&rc, sizeof rc, 1, stdout) != 1 || fwrite(out, sizeof out, 1, stdout) != 1) {
            return 1;
        }
    }
    return 0;
}
"""


def build_driver(export_dir: Path, tmp: Path) -> Path:
    """The driver linked with the library sources the export's CMakeLists.txt names."""
    cmake = (export_dir / "CMakeLists.txt").read_text()
    sources = re.search(r"add_library\(policy STATIC ([^)]*)\)", cmake).group(1).split()
    assert "policy_step.c" in sources
    (tmp / "driver.c").write_text(DRIVER)
    exe = tmp / "driver"
    subprocess.run(["gcc", *FLAGS, "-I", str(export_dir), str(tmp / "driver.c"),
                    *(str(export_dir / s) for s in sources), "-lm", "-o", str(exe)], check=True)
    return exe


def drive(exe: Path, states: np.ndarray, n_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(self-test result, rc per tick, outputs per tick as float32 bits) of one controller."""
    raw = subprocess.run([str(exe)], input=np.ascontiguousarray(states, np.float32).tobytes(),
                         capture_output=True, check=True).stdout
    self_test = np.frombuffer(raw[:4], np.float32)[0]
    ticks = np.frombuffer(raw[4:], np.int32).reshape(len(states), 1 + n_out)
    return self_test, ticks[:, 0], ticks[:, 1:].astype(np.uint32)


def before(step, reset, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rc, outputs as float32 bits) of the step as called before the API (ctypes)."""
    reset()
    ticks = [step(s) for s in states]
    return (np.array([rc for rc, _ in ticks]),
            np.array([y for _, y in ticks], np.float32).view(np.uint32))


@pytest.fixture(scope="module")
def cartpole_states(run_dir) -> np.ndarray:
    """A noise-free rollout of the fixture run, then the edge states (NaN, Inf, huge)."""
    from common.actor_file import load_actor
    from export.deployable import rollout_states

    mlp, meta = load_actor(run_dir / "actor.pt")
    pol = DeployablePolicy(get_system("cartpole"), meta["augmentation_group"], mlp)
    states, _ = rollout_states(pol, n_envs=2, steps=40)
    return np.concatenate([states, edge_states(get_system("cartpole"))])


def _cartpole_check(out_dir: Path, states: np.ndarray, tmp: Path):
    c = CPolicy.build(out_dir)
    self_test, rc, out = drive(build_driver(out_dir, tmp), states, c.n_out)
    want_rc, want = before(c.step, c.reset, states)
    assert (rc == want_rc).all() and (out == want).all()
    assert {0, -1} <= set(rc.tolist())  # finite and non-finite ticks both ran
    assert self_test == np.float32(c.self_test()) and 0.0 <= self_test <= TOL


def test_cartpole_run_through_the_step_api(run_dir, cartpole_states, tmp_path):
    out = export(load_run(run_dir), tmp_path / "export", cost=False).out_dir
    _cartpole_check(out, cartpole_states, tmp_path)


def test_foreign_network_with_a_system_through_the_step_api(cartpole_states, tmp_path):
    n_in = cgen.FullPolicy(get_system("cartpole"), "both").n_in
    torch.manual_seed(0)
    torch.save(nn.Sequential(nn.Linear(n_in, 16), nn.Tanh(), nn.Linear(16, 1)), tmp_path / "f.pt")
    out = export(load_torch_module(tmp_path / "f.pt"), tmp_path / "export", cost=False,
                 system="cartpole", augmentation_group="both").out_dir
    _cartpole_check(out, cartpole_states, tmp_path)


def test_quadruped_run_through_the_step_api(tmp_path):
    run = make_actor_run(tmp_path / "quad", "quadruped", "quadruped-aug")
    source = load_run(run)
    out = export(source, tmp_path / "export", cost=False).out_dir
    system, net = get_system("quadruped"), source.network
    roll = stepref.rollout(system, "both", net, 1, 60, seed=2)[0]
    rand = stepref.random_states(roll[None], 20, seed=2)[0]
    bad = roll[:3].copy()
    bad[1, 5] = np.nan
    states = np.concatenate([roll, rand, bad])
    c = CStep.build(out)
    self_test, rc, got = drive(build_driver(out, tmp_path), states, c.n_out)
    want_rc, want = before(c.step, lambda: c.reset(states[0]), states)
    assert (rc == want_rc).all() and (got == want).all()
    assert -1 in rc.tolist() and (rc == 0).sum() == len(states) - 1
    network_self_test = CPolicy.build(out).self_test()
    assert self_test == np.float32(c.self_test()) and network_self_test <= self_test <= TOL
